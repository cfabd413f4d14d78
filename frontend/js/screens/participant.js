// A participant's page: their record (editable), a new session, their sessions and trials with the
// trials' statistics, and how their identified model (IRC, f_max, tau) changed over sessions, as plots.

import { api, query } from "../api.js";
import { ircCurve, ircLimits, modelFmax } from "../model.js";
import { CONFIG, COLOURS, baseLayout, plotly } from "../plots.js";
import { downloadText, field, fmt, fmtTime, h, message, table, withButton } from "../dom.js";
import { participantForm } from "./participants.js";

const list = (page, ...keys) => Array.isArray(page) ? page
  : keys.map((k) => page && page[k]).find(Array.isArray) || [];

function newSessionForm(participant, ctx) {
  const device = h("select", { name: "device" },
    h("option", { value: "virtual" }, "virtual participant (training, demonstration)"),
    h("option", { value: "serial" }, "the station's stimulator and force sensor (REAL)"));
  const preset = h("input", { name: "virtual_participant", value: "paper",
    "aria-describedby": "vp-help" });
  const msg = h("p", { class: "msg" });
  const submit = h("button", { type: "submit", class: "btn btn-primary" }, "Open a session");
  const presetField = field("Virtual participant", preset,
    "A preset name (e.g. paper) or leave empty for the station's default.");
  device.addEventListener("change", () => { presetField.hidden = device.value !== "virtual"; });
  const form = h("form", { class: "card", "aria-label": "New session" },
    h("h2", {}, "New session"), h("div", { class: "grid-2" }, field("Devices", device), presetField),
    submit, msg);
  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    withButton(submit, msg, async () => {
      const body = { participant_id: participant.id, device: device.value };
      if (device.value === "virtual" && preset.value.trim()) body.virtual_participant = preset.value.trim();
      const session = await api.post("/sessions", body);
      ctx.go(`#/sessions/${session.id}`);
    });
  });
  return form;
}

export function metricsCell(m) {
  if (!m) return "–";
  return `mean ${fmt(m.mean)} N, max ${fmt(m.max)} N, std ${fmt(m.std)} N, RMSE ${fmt(m.rmse)} N`;
}

export function describeTrial(t) {
  const p = t.parameters || {};
  if (t.kind === "tracking") {
    const r = p.reference || {};
    const ref = r.kind === "sine" ? `sine ${r.amplitude} N / ${r.period_s} s`
      : r.kind === "step" ? `step ${r.amplitude} N` : r.kind || "";
    return `${p.controller || ""} ${ref}`.trim();
  }
  if (t.kind === "identification") return `identification (${p.mode || "full"})`;
  if (t.kind === "max_voltage_test") {
    const tol = t.result && (t.result.tolerated_max ?? t.result.tolerance);
    return tol !== undefined ? `max-voltage test: tolerated ${fmt(tol, 1)}` : "max-voltage test";
  }
  return t.kind;
}

function modelPlots(models, irBox, histBox) {
  if (!models.length) {
    irBox.replaceChildren(h("p", { class: "empty" }, "No identified model yet."));
    irBox.classList.remove("plot");
    histBox.hidden = true;
    return;
  }
  const P = plotly();
  const uMax = Math.max(...models.map((m) => ircLimits(m.model.irc).t_max * 1.1 || 100));
  const curves = models.map((m) => {
    const c = ircCurve(m.model.irc, uMax);
    return { name: `v${m.version} (${fmtTime(m.created_at)})`, x: c.u, y: c.f, mode: "lines" };
  });
  P.newPlot(irBox, curves, baseLayout({
    title: { text: "Recruitment curve (IRC) per model version", font: { size: 14 } },
    xaxis: { title: { text: "stimulation" } }, yaxis: { title: { text: "force (N)" } }, hovermode: "closest",
  }), CONFIG);
  const v = models.map((m) => m.version);
  P.newPlot(histBox, [
    { name: "f_max (N)", x: v, y: models.map((m) => modelFmax(m.model)), mode: "lines+markers",
      line: { color: COLOURS.force }, marker: { symbol: "circle", size: 9 } },
    { name: "tau (s)", x: v, y: models.map((m) => m.model.tau), mode: "lines+markers", yaxis: "y2",
      line: { color: COLOURS.stimulation, dash: "dash" }, marker: { symbol: "square", size: 9 } },
  ], baseLayout({
    title: { text: "f_max and tau over model versions", font: { size: 14 } },
    xaxis: { title: { text: "model version" }, dtick: 1 },
    yaxis: { title: { text: "f_max (N)" } },
    yaxis2: { title: { text: "tau (s)" }, overlaying: "y", side: "right" },
    hovermode: "closest",
  }), CONFIG);
}

export async function render(main, params, ctx) {
  const id = params.get("id");
  const msg = h("p", { class: "msg" });
  let participant;
  try {
    participant = await api.get(`/participants/${id}`);
  } catch (err) {
    main.append(h("h1", {}, "Participant"), h("p", { class: "msg msg-error", role: "alert" },
      err.detail || err.message));
    return;
  }
  const editBox = h("div");
  const editButton = h("button", { type: "button", class: "btn btn-secondary" }, "Edit");
  editButton.addEventListener("click", () => {
    const { form, focus } = participantForm(participant, (saved) => {
      participant = saved;
      ctx.go(`#/participants/${saved.id}`);
    });
    editBox.replaceChildren(form);
    focus();
  });
  const exportButton = h("button", { type: "button", class: "btn btn-secondary" }, "Export all data (JSON)");
  exportButton.addEventListener("click", () => withButton(exportButton, msg, async () => {
    const data = await api.get(`/participants/${id}/export`);
    downloadText(`participant-${participant.code}.json`, JSON.stringify(data, null, 2));
  }));

  const sessionsBox = h("div");
  const trialsBox = h("div");
  const irBox = h("div", { class: "plot", id: "model-irc-plot" });
  const histBox = h("div", { class: "plot", id: "model-history-plot" });

  main.append(
    h("div", { class: "page-head" }, h("h1", {}, `Participant ${participant.code}`), editButton, exportButton),
    h("dl", { class: "facts" },
      h("dt", {}, "Side"), h("dd", {}, participant.side || "–"),
      h("dt", {}, "Birth year"), h("dd", {}, participant.birth_year ?? "–"),
      h("dt", {}, "Condition"), h("dd", {}, participant.condition || "–"),
      h("dt", {}, "Notes"), h("dd", {}, participant.notes || "–")),
    msg, editBox, newSessionForm(participant, ctx),
    h("h2", {}, "Sessions"), sessionsBox,
    h("h2", {}, "Trials"), trialsBox,
    h("h2", {}, "Model over sessions"), h("div", { class: "grid-2" }, irBox, histBox));

  const [sessions, trials, models] = await Promise.all([
    api.get(`/sessions${query({ participant_id: id })}`).catch(() => []),
    api.get(`/trials${query({ participant_id: id, limit: 500 })}`).catch(() => []),
    api.get(`/participants/${id}/models`).catch(() => []),
  ]);
  sessionsBox.replaceChildren(table([
    { label: "Session", render: (s) => h("a", { href: `#/sessions/${s.id}` }, `#${s.id}`) },
    { label: "Opened", render: (s) => fmtTime(s.created_at) },
    { label: "Devices", render: (s) => s.device },
    { label: "Status", render: (s) => s.status },
    { label: "Tolerated max", render: (s) => fmt(s.tolerated_max, 1) },
  ], list(sessions, "items", "sessions"), { empty: "No sessions yet." }));
  trialsBox.replaceChildren(table([
    { label: "Trial", render: (t) => h("a", { href: `#/trials/${t.id}` }, `#${t.id}`) },
    { label: "Session", render: (t) => `#${t.session_id}` },
    { label: "Started", render: (t) => fmtTime(t.started_at) },
    { label: "What", render: describeTrial },
    { label: "Status", render: (t) => t.status },
    { label: "Statistics (|e| on the steady-state window)", render: (t) => metricsCell(t.metrics) },
    { label: "Pain", render: (t) => t.pain_rating ?? "–" },
  ], list(trials, "items", "trials"), { empty: "No trials yet." }));
  try {
    modelPlots(list(models, "items", "models").filter((m) => m.model), irBox, histBox);
  } catch (err) {
    message(msg, err.message, "error");
  }
  return () => {
    for (const el of [irBox, histBox]) { try { plotly().purge(el); } catch { /* not drawn */ } }
  };
}
