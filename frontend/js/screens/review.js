// Trial review: the interactive plot, the statistics beside the paper's definitions, the events
// (clamps, faults, e-stop), notes and pain rating, CSV/JSON downloads and the report page.

import { api } from "../api.js";
import { metricsTable } from "../metrics.js";
import { CONFIG, finiteMax, plotly, trialLayout, trialTraces } from "../plots.js";
import { fetchSamples } from "../samples.js";
import { fmt, fmtTime, h, table } from "../dom.js";
import { notesForm } from "../session/tracking.js";
import { describeTrial } from "./participant.js";

const list = (page) => (Array.isArray(page) ? page : (page && (page.items || page.events)) || []);

export async function render(main, params) {
  const id = params.get("id");
  let trial;
  try {
    trial = await api.get(`/trials/${id}`);
  } catch (err) {
    main.append(h("h1", {}, `Trial ${id}`), h("p", { class: "msg msg-error", role: "alert" },
      err.detail || err.message));
    return undefined;
  }
  const plotEl = h("div", { class: "plot review-plot", id: "review-plot" });
  const samplesNote = h("p", { class: "msg" }, "Loading samples…");
  const events = list(trial.events);
  const downloads = h("p", { class: "downloads" },
    h("a", { class: "btn btn-secondary", id: "download-csv", href: `/api/trials/${id}/samples?format=csv`,
      download: `trial-${id}.csv` }, "Download CSV"), " ",
    h("a", { class: "btn btn-secondary", id: "download-json", href: `/api/trials/${id}/samples?format=json`,
      download: `trial-${id}.json` }, "Download JSON"), " ",
    h("a", { class: "btn btn-secondary", id: "report-link", href: `/api/trials/${id}/report`,
      target: "_blank", rel: "noopener" }, "Report page"));
  const p = trial.parameters || {};
  const eventsBox = h("div", { id: "trial-events" });
  // Event times are the station's clock; shown from the trial's first sample once the samples are in.
  const showEvents = (t0) => eventsBox.replaceChildren(table([
    { label: t0 === null ? "station time (s)" : "t (s)", render: (e) => fmt(e.t_s == null ? null
      : e.t_s - (t0 ?? 0), 3) },
    { label: "event", render: (e) => e.kind },
    { label: "reason", render: (e) => e.reason || "–" },
  ], events, { empty: "No events." }));
  showEvents(null);
  main.append(
    h("div", { class: "page-head" }, h("h1", {}, `Trial #${trial.id}: ${describeTrial(trial)}`)),
    h("dl", { class: "facts" },
      h("dt", {}, "Status"), h("dd", { id: "trial-status" }, trial.status + (trial.reason ? `: ${trial.reason}` : "")),
      h("dt", {}, "Session"), h("dd", {}, h("a", { href: `#/sessions/${trial.session_id}` }, `#${trial.session_id}`)),
      h("dt", {}, "Started"), h("dd", {}, fmtTime(trial.started_at)),
      h("dt", {}, "Ended"), h("dd", {}, fmtTime(trial.ended_at)),
      h("dt", {}, "Samples"), h("dd", { id: "trial-sample-count" }, trial.sample_count ?? "–"),
      h("dt", {}, "Clamps"), h("dd", {}, trial.clamp_count ?? "–"),
      p.controller ? [h("dt", {}, "Controller"), h("dd", {}, p.controller)] : null),
    downloads,
    h("div", { class: "review-grid" },
      h("div", {}, plotEl, samplesNote),
      h("div", {}, metricsTable(trial.metrics))),
    h("h2", {}, "Events"), eventsBox,
    h("h2", {}, "Notes"), notesForm(trial),
    p && Object.keys(p).length ? h("details", {}, h("summary", {}, "Parameters and model (JSON)"),
      h("pre", {}, JSON.stringify({ parameters: p, model: trial.model, result: trial.result }, null, 2))) : null);

  try {
    const samples = await fetchSamples(id);
    const ref = (p.reference && p.reference.amplitude) || 0;
    plotly().newPlot(plotEl, trialTraces(samples), trialLayout({
      forceMax: Math.max(finiteMax(samples.map((s) => s.force_n), 1), ref) * 1.15,
      stimMax: finiteMax(samples.map((s) => s.stimulation), 1) * 1.1 || 1,
      xRange: samples.length ? [0, samples[samples.length - 1].t_s - samples[0].t_s] : undefined,
    }), CONFIG);
    if (samples.length) showEvents(samples[0].t_s);
    samplesNote.textContent = `${samples.length} samples.` +
      (samples.length ? ` Zoom with the mouse; double-click to reset.` : "");
  } catch (err) {
    samplesNote.textContent = `Samples could not be loaded: ${err.detail || err.message}`;
    samplesNote.className = "msg msg-error";
  }
  return () => { try { plotly().purge(plotEl); } catch { /* not drawn */ } };
}
