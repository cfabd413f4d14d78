// The live panel of the session screen: the running procedure's plot, its progress, the sequence-gap note,
// and during every procedure the large "Participant asks to stop" button (in the max-voltage test it also
// marks the tolerance) beside the clinician's normal stop.

import { api } from "../api.js";
import { LivePlot } from "../live.js";
import { fmt, h, message, withButton } from "../dom.js";

const KIND_TITLE = {
  max_voltage_test: "Max-voltage test",
  identification: "Identification",
  tracking: "Tracking trial",
};

export function createProcedurePanel(sessionId) {
  const title = h("h2", { id: "live-title" }, "Live");
  const plotEl = h("div", { class: "plot live-plot", id: "live-plot", role: "img",
    "aria-label": "Live plot: reference, force, observer estimate and stimulation" });
  const progress = h("progress", { id: "procedure-progress", max: 1, value: 0, "aria-label": "Progress" });
  const progressText = h("span", { id: "procedure-progress-text" }, "No procedure running.");
  const reading = h("span", { id: "live-reading", class: "live-reading" }, "");
  const gapNote = h("p", { id: "gap-note", class: "msg msg-warning", role: "status", hidden: true });
  const msg = h("p", { class: "msg" });
  const stopParticipant = h("button", { type: "button", id: "participant-stop",
    class: "btn btn-participant-stop", disabled: true }, "Participant asks to stop");
  const stopNormal = h("button", { type: "button", id: "procedure-stop", class: "btn btn-secondary",
    disabled: true }, "Stop (ramp down)");
  const el = h("section", { class: "card live-panel", "aria-labelledby": "live-title" },
    h("div", { class: "live-head" }, title, reading),
    h("div", { class: "progress-row" }, progress, progressText),
    h("div", { class: "stop-row" }, stopParticipant, stopNormal),
    gapNote, msg, plotEl);

  let plot = null;
  let active = null; // {trial_id, kind, duration_s}
  let lastSample = null;

  stopParticipant.addEventListener("click", () => withButton(stopParticipant, msg, async () => {
    // In the max-voltage test the participant's stop is the tolerance mark (DESIGN.md section 3).
    const path = active && active.kind === "max_voltage_test"
      ? `/sessions/${sessionId}/max-voltage-test/tolerance` : `/sessions/${sessionId}/participant-stop`;
    await api.post(path, {});
    message(msg, active && active.kind === "max_voltage_test"
      ? "Tolerance marked: stimulation is ramping down." : "Stopping: stimulation is ramping down.", "ok");
  }));
  stopNormal.addEventListener("click", () => withButton(stopNormal, msg, async () => {
    await api.post(`/sessions/${sessionId}/stop`, {});
    message(msg, "Stopping: stimulation is ramping down.", "ok");
  }));

  function ensurePlot() {
    if (!plot) plot = new LivePlot(plotEl, { windowS: 20 });
    return plot;
  }

  function setActive(trial, { forceMax, stimMax } = {}) {
    const wasId = active && active.trial_id;
    active = trial;
    const running = Boolean(trial);
    stopParticipant.disabled = !running;
    stopNormal.disabled = !running;
    stopParticipant.textContent = running && trial.kind === "max_voltage_test"
      ? "Participant asks to stop (marks the tolerance)" : "Participant asks to stop";
    stopParticipant.classList.toggle("armed", running);
    if (running && trial.trial_id !== wasId) {
      title.textContent = `Live: ${KIND_TITLE[trial.kind] || trial.kind} (trial #${trial.trial_id})`;
      ensurePlot().reset(trial.trial_id, { forceMax, stimMax });
      gapNote.hidden = true;
      message(msg, "");
      progress.value = 0;
      progressText.textContent = "Starting…";
    }
    if (!running) {
      progress.value = 0;
      progressText.textContent = wasId ? "Procedure ended." : "No procedure running.";
    }
  }

  function onSamples(samples) {
    lastSample = samples[samples.length - 1];
    reading.textContent = `force ${fmt(lastSample.force_n)} N · stimulation ${fmt(lastSample.stimulation, 1)}`;
    if (!active) return;
    ensurePlot().push(samples);
    const t = lastSample.t_s;
    if (active.duration_s) {
      progress.max = active.duration_s;
      progress.value = Math.min(t, active.duration_s);
      progressText.textContent = `${fmt(t, 1)} s of ${fmt(active.duration_s, 1)} s`;
    } else {
      progress.removeAttribute("value"); // indeterminate: the staircase climbs until the stop
      progressText.textContent = `${fmt(t, 1)} s · stimulation ${fmt(lastSample.stimulation, 1)}`;
    }
  }

  function onGap(gap) {
    gapNote.hidden = false;
    gapNote.textContent = `Display skipped ${gap.total} sample${gap.total === 1 ? "" : "s"} ` +
      `(sequence gap at t = ${fmt(gap.at_t_s, 2)} s): the browser fell behind; the recording is complete.`;
  }

  return {
    el,
    setActive,
    onSamples,
    onGap,
    lastSample: () => lastSample,
    active: () => active,
    plot: () => plot,
    destroy() { plot?.destroy(); },
  };
}
