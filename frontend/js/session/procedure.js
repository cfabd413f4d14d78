// The live panel of the session screen: the running procedure's plot, its progress, the sequence-gap note,
// and during every procedure the large "Participant asks to stop" button (in the max-voltage test it also
// marks the tolerance) beside the clinician's normal stop.

import { api } from "../api.js";
import { LivePlot } from "../live.js";
import { fmt, h, message, withButton } from "../dom.js";
import { onStatus } from "../station.js";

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
  let lastSampleAt = 0;
  let station = {};

  // The reading follows the stream; when the stream is quiet (nothing ticking, or the browser behind)
  // the stimulation shown is the station's own, never a stale sample's.
  function showReading() {
    const quiet = performance.now() - lastSampleAt > 1000;
    const stim = quiet && typeof station.intensity === "number" ? station.intensity
      : lastSample ? lastSample.stimulation : null;
    const force = lastSample ? `force ${fmt(lastSample.force_n)} N${quiet ? " (last sample)" : ""} · ` : "";
    // A latched e-stop or fault means zero from the next tick on (the gate): no older sample may say more.
    const latched = station.state === "estop" ? "E-STOP" : station.state === "fault" ? "fault" : null;
    reading.textContent = latched ? `${force}stimulation off (${latched})`
      : stim === null ? "" : `${force}stimulation ${fmt(stim, 1)}`;
  }
  const offStatus = onStatus((st) => {
    station = st;
    showReading();
  });
  const readingTimer = setInterval(showReading, 500);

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

  let ranges = { forceMax: 30, stimMax: 100 };

  function ensurePlot() {
    if (!plot) plot = new LivePlot(plotEl, { windowS: 20, ...ranges });
    return plot;
  }

  // The plot follows the stream: a sample of a new trial starts a new picture at once, before the REST
  // view of the session has caught up, so that no point of the trial is missed.
  const starts = new Map(); // trial id -> station time of its first tick (from procedure_started)

  function followTrial(trialId) {
    const p = ensurePlot();
    const id = String(trialId);
    if (p.trialId !== id) {
      p.reset(id, { ...ranges, t0: starts.get(id) ?? null });
      gapNote.hidden = true;
    }
    return p;
  }

  // procedure_started carries the station time of the tick before the procedure's first one.
  function onEvent(event, periodS) {
    if (event.kind === "procedure_started" && event.trial_id != null && typeof event.t_s === "number") {
      starts.set(String(event.trial_id), event.t_s + (periodS || 0.01));
    }
  }

  function setActive(trial, newRanges = {}) {
    const wasId = active && active.trial_id;
    active = trial;
    const running = Boolean(trial);
    stopParticipant.disabled = !running;
    stopNormal.disabled = !running;
    stopParticipant.textContent = running && trial.kind === "max_voltage_test"
      ? "Participant asks to stop (marks the tolerance)" : "Participant asks to stop";
    stopParticipant.classList.toggle("armed", running);
    if (newRanges.forceMax) ranges = { ...ranges, ...newRanges };
    if (running && String(trial.trial_id) !== String(wasId)) {
      title.textContent = `Live: ${KIND_TITLE[trial.kind] || trial.kind} (trial #${trial.trial_id})`;
      const p = ensurePlot();
      if (p.trialId !== String(trial.trial_id)) followTrial(trial.trial_id);
      else p.setRanges(ranges);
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
    lastSampleAt = performance.now();
    showReading();
    const inTrial = samples.filter((x) => x.trial_id !== null && x.trial_id !== undefined);
    if (!inTrial.length) return;
    followTrial(inTrial[0].trial_id).push(inTrial);
    const t = plot.t0 !== null ? lastSample.t_s - plot.t0 : 0;
    if (active && active.duration_s) {
      progress.max = active.duration_s;
      progress.value = Math.min(t, active.duration_s);
      progressText.textContent = `${fmt(t, 1)} s of ${fmt(active.duration_s, 1)} s`;
    } else {
      progress.removeAttribute("value"); // indeterminate: e.g. the staircase climbs until the stop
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
    onEvent,
    lastSample: () => lastSample,
    show: () => ensurePlot(), // once the panel is on the page (plotly needs its size)
    active: () => active,
    plot: () => plot,
    destroy() {
      offStatus();
      clearInterval(readingTimer);
      plot?.destroy();
    },
  };
}
