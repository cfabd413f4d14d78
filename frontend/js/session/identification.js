// Step 4: identification. Runs the experiment (progress shown live), then shows the fit table, the
// recruitment curve over the measured steady points, and the model's force over the measured force.

import { api } from "../api.js";
import { ircCurve, modelFmax, modelForce } from "../model.js";
import { CONFIG, COLOURS, baseLayout, finiteMax, plotly } from "../plots.js";
import { fetchSamples, steadyPoints } from "../samples.js";
import { field, fmt, h, message, table, withButton } from "../dom.js";

export function identificationOf(trial) {
  if (!trial) return null;
  const r = trial.result || {};
  return r.identification || (r.irc ? r : null);
}

// The identification report of a completed trial (the "identification" object of DESIGN.md section 5):
// from the trial's result, or from the participant's model history, where each model keeps its report.
async function loadIdentification(summary) {
  const trial = await api.get(`/trials/${summary.id}`);
  let ident = identificationOf(trial);
  let model = trial.model && trial.model.irc ? trial.model : null;
  if (!ident || !model) {
    const models = await api.get(`/participants/${trial.participant_id}/models`);
    const m = (Array.isArray(models) ? models : models.items || []).find((x) => x.trial_id === trial.id);
    if (m) {
      ident = ident || m.identification;
      model = model || m.model;
    }
  }
  if (ident && !model) model = { irc: ident.irc, lad: ident.lad, tau: ident.tau };
  return { trial, ident, model };
}

function fitTable(ident) {
  const rows = (ident.irc && ident.irc.fit_table) || ident.fit_table || [];
  const chosen = ident.irc && ident.irc.order;
  return table([
    { label: "IRC order", render: (r) => (r.order === chosen ? `${r.order} (chosen)` : r.order) },
    { label: "R²", render: (r) => fmt(r.r2, 4) },
    { label: "adjusted R²", render: (r) => fmt(r.adj_r2, 4) },
    { label: "RMSE (N)", render: (r) => fmt(r.rmse, 3) },
  ], rows, { caption: "Polynomial recruitment curve fits (paper sec. 2.2.2)", empty: "No fit table." });
}

export function create({ sessionId, reload }) {
  const mode = h("select", { name: "mode", id: "ident-mode" },
    h("option", { value: "full" }, "full: recruitment curve, dynamics and delay"),
    h("option", { value: "irc" }, "quick: recruitment curve only (keeps the last dynamics)"));
  const go = h("button", { type: "button", id: "ident-start", class: "btn btn-primary" },
    "Start identification");
  const why = h("p", { class: "msg" });
  const msg = h("p", { class: "msg" });
  const summary = h("div", { id: "ident-summary" });
  const fitBox = h("div", { id: "fit-table" });
  const ircPlot = h("div", { class: "plot", id: "irc-plot" });
  const fitPlot = h("div", { class: "plot", id: "model-vs-data-plot" });
  let shownTrial = null;

  go.addEventListener("click", () => withButton(go, msg, async () => {
    await api.post(`/sessions/${sessionId}/identification`, { mode: mode.value });
    await reload();
  }));

  async function showResult(row, unit) {
    shownTrial = row.id;
    const { trial, ident, model } = await loadIdentification(row);
    if (!ident || !ident.irc) {
      message(msg, `Identification trial #${trial.id} has no fitted model.`, "warning");
      return;
    }
    summary.replaceChildren(h("dl", { class: "facts" },
      h("dt", {}, "f_max"), h("dd", {}, `${fmt(ident.irc.f_max)} N`),
      h("dt", {}, "t_min / t_max"), h("dd", {}, `${fmt(ident.irc.t_min, 1)} / ${fmt(ident.irc.t_max, 1)} ${unit}`),
      h("dt", {}, "tau (delay)"), h("dd", {}, `${fmt(ident.tau, 3)} s` +
        (ident.tau_paper_rule != null ? ` (paper's rule: ${fmt(ident.tau_paper_rule, 3)} s)` : "")),
      h("dt", {}, "LAD"), h("dd", {}, ident.lad ? `b0 ${fmt(ident.lad.b0, 3)}, a1 ${fmt(ident.lad.a1, 3)}, ` +
        `a0 ${fmt(ident.lad.a0, 3)}; fit ${fmt(ident.lad.fit_percent, 1)} %` : "–")));
    fitBox.replaceChildren(fitTable(ident));
    const samples = await fetchSamples(trial.id);
    const P = plotly();
    const uMax = Math.max(finiteMax(samples.map((s) => s.stimulation), 0), ident.irc.t_max || 0) * 1.05 || 100;
    const curve = ircCurve(ident.irc, uMax);
    const pts = steadyPoints(samples);
    P.react(ircPlot, [
      { name: "measured (steady)", x: pts.map((p) => p.u), y: pts.map((p) => p.f), mode: "markers",
        marker: { color: COLOURS.data, symbol: "circle-open", size: 8 } },
      { name: "identified IRC", x: curve.u, y: curve.f, mode: "lines", line: { color: COLOURS.model, width: 3 } },
    ], baseLayout({ title: { text: "Recruitment curve over the data", font: { size: 14 } },
      xaxis: { title: { text: `stimulation (${unit})` } }, yaxis: { title: { text: "force (N)" } },
      hovermode: "closest" }), CONFIG);
    const t = samples.map((s) => s.t_s);
    const periodS = samples.length > 1 ? (t[t.length - 1] - t[0]) / (t.length - 1) : 0.01;
    const predicted = modelForce(model, samples.map((s) => s.stimulation), periodS);
    P.react(fitPlot, [
      { name: "measured force", x: t, y: samples.map((s) => s.force_n), mode: "lines",
        line: { color: COLOURS.force, width: 1 } },
      { name: "model force", x: t, y: predicted, mode: "lines", line: { color: COLOURS.model, dash: "dash", width: 2 } },
    ], baseLayout({ title: { text: "Model vs measured force", font: { size: 14 } },
      xaxis: { title: { text: "time (s)" } }, yaxis: { title: { text: "force (N)" } } }), CONFIG);
  }

  const el = h("div", {},
    h("p", {}, "The station stimulates with a designed input below the tolerated maximum and fits the " +
      "recruitment curve (IRC), the activation dynamics (LAD) and the delay."),
    field("Mode", mode), go, why, msg, summary, fitBox, ircPlot, fitPlot);

  return {
    id: "identification",
    title: "Identification",
    el,
    state(s) {
      if (s.toleratedMax == null) return { status: "locked", note: "run the max-voltage test first" };
      if (s.active && s.active.kind === "identification") return { status: "running", note: "stimulating" };
      if (s.model) return { status: "done", note: `f_max ${fmt(modelFmax(s.model))} N` };
      return { status: "available", note: "identify the model" };
    },
    update(s) {
      const reason = s.closed ? "The session is closed."
        : s.toleratedMax == null ? "Run the max-voltage test first: identification stays below its result."
          : s.active ? "Another procedure is running." : s.stationBlocked || "";
      go.disabled = Boolean(reason);
      mode.disabled = Boolean(reason);
      message(why, reason, "info");
      const last = s.lastOf("identification");
      if (last && last.status === "completed" && s.model && shownTrial !== last.id) {
        showResult(last, s.unit).catch((err) => message(msg, err.detail || err.message, "error"));
      } else if (last && ["aborted", "interrupted"].includes(last.status) && shownTrial !== last.id) {
        message(msg, `Identification trial #${last.id} ${last.status}` +
          (last.reason ? `: ${last.reason}` : "") + ".", "warning");
      }
    },
    destroy() {
      for (const p of [ircPlot, fitPlot]) { try { plotly().purge(p); } catch { /* not drawn */ } }
    },
  };
}
