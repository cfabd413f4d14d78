// Step 5: the tuning preview. The identified model is simulated with the chosen controller and reference
// (POST /api/simulate) before anything reaches the participant; the tracking trial with exactly these
// settings is enabled only after its preview.

import { api } from "../api.js";
import { modelFmax } from "../model.js";
import { CONFIG, finiteMax, plotly, trialLayout, trialTraces } from "../plots.js";
import { toRecords } from "../samples.js";
import { busy, field, fmt, h, message, withButton } from "../dom.js";
import { metricsTable } from "../metrics.js";

const PREVIEW_MAX_S = 120;

export const CONTROLLERS = [
  ["hybrid-adrc", "hybrid ADRC (tuned default)"],
  ["hybrid-adrc-paper", "hybrid ADRC, the paper's values"],
  ["ladrc", "linear ADRC"],
  ["pid", "PID (feedforward, anti-windup)"],
  ["pid-plain", "PID, plain"],
];

// The paper's protocol (MATH.md section 4): steps 7 s, sines of period 8 s over 16 s.
export const PROTOCOL = [
  { kind: "step", amplitude: 10, duration_s: 7 }, { kind: "step", amplitude: 15, duration_s: 7 },
  { kind: "step", amplitude: 20, duration_s: 7 }, { kind: "sine", amplitude: 10, period_s: 8, duration_s: 16 },
  { kind: "sine", amplitude: 15, period_s: 8, duration_s: 16 },
  { kind: "sine", amplitude: 20, period_s: 8, duration_s: 16 },
];

export function describeReference(r) {
  return r.kind === "sine" ? `sine ${r.amplitude} N / ${r.period_s} s` : `${r.kind} ${r.amplitude} N`;
}

export function create({ sessionId, onChange }) {
  const controller = h("select", { name: "controller", id: "controller" },
    CONTROLLERS.map(([v, label]) => h("option", { value: v }, label)));
  const kind = h("select", { name: "kind", id: "reference-kind" },
    h("option", { value: "step" }, "step"), h("option", { value: "sine" }, "sine (0 to amplitude)"));
  const amplitude = h("input", { type: "number", id: "reference-amplitude", min: 0, step: "any", value: 10 });
  const period = h("input", { type: "number", id: "reference-period", min: 0.5, step: "any", value: 8 });
  const duration = h("input", { type: "number", id: "trial-duration", min: 1, step: "any", value: 7 });
  const periodField = field("Sine period (s)", period);
  periodField.hidden = true;
  const presets = h("div", { class: "presets", role: "group", "aria-label": "The paper's protocol" },
    h("span", {}, "Paper protocol: "),
    PROTOCOL.map((p) => {
      const b = h("button", { type: "button", class: "btn btn-small" }, describeReference(p));
      b.addEventListener("click", () => {
        kind.value = p.kind;
        amplitude.value = p.amplitude;
        if (p.period_s) period.value = p.period_s;
        duration.value = p.duration_s;
        changed();
      });
      return b;
    }));
  const go = h("button", { type: "button", id: "preview-run", class: "btn btn-primary" },
    "Preview on the model");
  const why = h("p", { class: "msg" });
  const msg = h("p", { class: "msg" });
  const plotEl = h("div", { class: "plot", id: "preview-plot" });
  const metricsBox = h("div", { id: "preview-metrics" });
  let model = null;
  let previewed = null; // the spec key the last preview was run with

  function spec() {
    const reference = { kind: kind.value, amplitude: Number(amplitude.value) };
    if (kind.value === "sine") reference.period_s = Number(period.value);
    return { controller: controller.value, reference, duration_s: Number(duration.value) };
  }
  const keyOf = (s) => JSON.stringify(s);

  function changed() {
    periodField.hidden = kind.value !== "sine";
    onChange();
  }
  for (const input of [controller, kind, amplitude, period, duration]) input.addEventListener("input", changed);
  kind.addEventListener("change", () => {
    duration.value = kind.value === "sine" ? 16 : 7;
    changed();
  });

  go.addEventListener("click", () => withButton(go, msg, async () => {
    const s = spec();
    // The first design for a new model (the tuner) takes a while; show that something is happening.
    const done = busy(msg, "Designing the controller for this model and simulating…");
    // The preview runs on this session's identified model, the one the station designs the controller for,
    // over at most the first PREVIEW_MAX_S of the trial (the server's limit for a simulation).
    const previewS = Math.min(s.duration_s, PREVIEW_MAX_S);
    let result;
    try {
      result = await api.post("/simulate", { ...s, duration_s: previewS, session_id: sessionId });
    } finally {
      done();
    }
    const samples = toRecords(result.samples || result.run || result.trial || result);
    const fMax = modelFmax(model) || finiteMax(samples.map((x) => x.force_n), 30);
    plotly().react(plotEl, trialTraces(samples), trialLayout({
      forceMax: Math.max(fMax, s.reference.amplitude) * 1.15,
      stimMax: finiteMax(samples.map((x) => x.stimulation), 1) * 1.1,
      xRange: [0, previewS], title: `Preview on the identified model: ${s.controller}, ` +
        describeReference(s.reference) + (previewS < s.duration_s ? ` (first ${previewS} s)` : "") }), CONFIG);
    metricsBox.replaceChildren(metricsTable(result.metrics, "Simulated statistics"));
    previewed = keyOf(s);
    message(msg, "Preview done. If it looks right, run the trial on the participant below.", "ok");
    onChange();
  }));

  const el = h("div", {},
    h("p", {}, "Choose the controller and the reference; the identified model runs it first, here, with no " +
      "stimulation."),
    h("div", { class: "grid-3" }, field("Controller", controller), field("Reference", kind),
      field("Amplitude (N)", amplitude), periodField, field("Duration (s)", duration)),
    presets, go, why, msg, plotEl, metricsBox);

  return {
    id: "tuning",
    title: "Tuning preview",
    el,
    spec,
    isPreviewed: () => previewed !== null && previewed === keyOf(spec()),
    state(s) {
      if (!s.model) return { status: "locked", note: "identify the model first" };
      if (previewed) return { status: "done", note: "previewed" };
      return { status: "available", note: "simulate before stimulating" };
    },
    update(s) {
      model = s.model;
      const fMax = modelFmax(s.model);
      const a = Number(amplitude.value);
      const reason = !s.model ? "Identify the model first: the preview runs on it."
        : !(a > 0) ? "Enter an amplitude above 0 N."
          : fMax && a > fMax ? `The amplitude ${fmt(a, 1)} N is above the identified f_max ` +
            `(${fmt(fMax, 1)} N): the muscle cannot produce it.` : "";
      go.disabled = Boolean(reason) || s.closed;
      message(why, reason, reason && s.model ? "warning" : "info");
    },
    destroy() { try { plotly().purge(plotEl); } catch { /* not drawn */ } },
  };
}
