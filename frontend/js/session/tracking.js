// Step 6: tracking trials on the participant, with the settings just previewed. Live in the panel;
// when a trial ends: its error statistics, notes and the participant's pain rating (0-10).

import { api } from "../api.js";
import { metricsTable } from "../metrics.js";
import { busy, field, fmt, h, message, withButton } from "../dom.js";
import { describeReference } from "./tuning.js";

export function notesForm(trial, onSaved) {
  const notes = h("textarea", { name: "notes", rows: 3, id: `notes-${trial.id}` }, trial.notes || "");
  const pain = h("input", { type: "number", name: "pain_rating", min: 0, max: 10, step: 1,
    id: `pain-${trial.id}`, value: trial.pain_rating ?? "" });
  const save = h("button", { type: "submit", class: "btn btn-secondary" }, "Save notes and pain rating");
  const msg = h("p", { class: "msg" });
  const form = h("form", { class: "notes-form", "aria-label": `Notes for trial ${trial.id}` },
    field("Notes", notes),
    field("Pain rating (0 = none, 10 = worst imaginable)", pain),
    save, msg);
  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    const value = pain.value === "" ? null : Number(pain.value);
    if (value !== null && !(Number.isInteger(value) && value >= 0 && value <= 10)) {
      message(msg, "Pain rating: a whole number from 0 to 10.", "error");
      pain.focus();
      return;
    }
    withButton(save, msg, async () => {
      const saved = await api.patch(`/trials/${trial.id}`, { notes: notes.value, pain_rating: value });
      message(msg, "Saved.", "ok");
      onSaved?.(saved);
    });
  });
  return form;
}

export function create({ sessionId, reload, tuning }) {
  const go = h("button", { type: "button", id: "tracking-start", class: "btn btn-primary btn-large" },
    "Start trial on the participant");
  const what = h("p", { id: "tracking-what" });
  const why = h("p", { class: "msg" });
  const msg = h("p", { class: "msg" });
  const resultBox = h("div", { id: "tracking-result" });
  let shownTrial = null;
  let pending = null; // the trial just started: its result replaces the last one's

  go.addEventListener("click", () => withButton(go, msg, async () => {
    resultBox.replaceChildren();
    const done = busy(msg, "Starting the trial…");
    let trialId;
    try {
      ({ trial_id: trialId } = await api.post(`/sessions/${sessionId}/tracking`, tuning.spec()));
    } finally {
      done();
    }
    shownTrial = null;
    pending = trialId;
    await reload();
  }));

  function showResult(trial) {
    shownTrial = trial.id;
    const p = trial.parameters || {};
    const head = h("h3", {}, `Trial #${trial.id}: ${p.controller || ""} ` +
      `${p.reference ? describeReference(p.reference) : ""} — ${trial.status}`);
    const reason = trial.reason ? h("p", { class: "msg msg-warning" }, trial.reason) : null;
    resultBox.replaceChildren(...[head, reason, metricsTable(trial.metrics),
      h("p", {}, h("a", { href: `#/trials/${trial.id}` }, "Review this trial"), " · ",
        h("a", { href: `/api/trials/${trial.id}/samples?format=csv` }, "CSV"), " · ",
        h("a", { href: `/api/trials/${trial.id}/report`, target: "_blank", rel: "noopener" }, "Report")),
      notesForm(trial)].filter(Boolean));
  }

  const el = h("div", {}, what, go, why, msg, resultBox);

  return {
    id: "tracking",
    title: "Tracking trials",
    el,
    state(s) {
      if (!s.model) return { status: "locked", note: "identify the model first" };
      if (s.active && s.active.kind === "tracking") return { status: "running", note: "stimulating" };
      const n = s.trials.filter((t) => t.kind === "tracking").length;
      return n ? { status: "done", note: `${n} trial${n === 1 ? "" : "s"}` }
        : { status: "available", note: "preview, then run" };
    },
    update(s) {
      const spec = tuning.spec();
      what.textContent = `Settings: ${spec.controller}, ${describeReference(spec.reference)}, ` +
        `${fmt(spec.duration_s, 1)} s (change them in the tuning preview).`;
      const reason = s.closed ? "The session is closed."
        : s.toleratedMax == null ? "Run this session's max-voltage test first."
          : !s.model ? "Identify the model first."
            : s.active ? "A procedure is running."
              : s.stationBlocked ? s.stationBlocked
                : !tuning.isPreviewed() ? "Preview these settings on the model first (tuning preview)." : "";
      go.disabled = Boolean(reason);
      message(why, reason, "info");
      const last = s.lastOf("tracking");
      if (last && pending !== null && last.id < pending) return; // the list has not caught up yet
      if (last && last.status !== "running" && shownTrial !== last.id) showResult(last);
    },
  };
}
