// The session screen: walks the paper's order (checklist -> devices -> max-voltage test ->
// identification -> tuning preview -> tracking trials), each step enabled only when it is valid, with the
// live panel (plot, progress, "participant asks to stop") beside it. The server is the judge of every
// precondition (409/422 with a sentence); the screen mirrors them so that buttons are enabled only when
// the step is valid.

import { api, query } from "../api.js";
import { modelFmax } from "../model.js";
import { LiveStream } from "../live.js";
import { h, message, withButton } from "../dom.js";
import { onStatus, stationStatus } from "../station.js";
import { createProcedurePanel } from "./procedure.js";
import * as checklist from "./checklist.js";
import * as devices from "./devices.js";
import * as mvt from "./mvt.js";
import * as identification from "./identification.js";
import * as tuning from "./tuning.js";
import * as tracking from "./tracking.js";

const STATUS_ICON = { done: "✔", running: "⚡", available: "○", locked: "✕" };
const list = (page) => (Array.isArray(page) ? page : (page && (page.items || page.trials)) || []);

// The model the station uses for this session: the newest one identified in it (GET /sessions/{id}).
function modelFrom(session) {
  return session.model && session.model.irc ? session.model : null;
}

export async function render(main, params, ctx) {
  const sessionId = Number(params.get("id"));
  const msg = h("p", { class: "msg" });
  let session;
  try {
    session = await api.get(`/sessions/${sessionId}`);
  } catch (err) {
    main.append(h("h1", {}, `Session ${sessionId}`), h("p", { class: "msg msg-error", role: "alert" },
      err.detail || err.message));
    return undefined;
  }
  let state = null;
  let selected = null;
  let userPicked = false;

  const panel = createProcedurePanel(sessionId);
  const reload = () => load();
  const tuningStep = tuning.create({ sessionId, onChange: () => state && updateAll() });
  const steps = [
    checklist.create({ sessionId, reload }),
    devices.create({ sessionId, reload, panel }),
    mvt.create({ sessionId, reload }),
    identification.create({ sessionId, reload }),
    tuningStep,
    tracking.create({ sessionId, reload, tuning: tuningStep }),
  ];

  const title = h("h1", {}, `Session #${sessionId}`);
  const participantLink = h("a", { href: `#/participants/${session.participant_id}` }, "participant");
  const closeButton = h("button", { type: "button", class: "btn btn-secondary", id: "session-close" },
    "Close session");
  closeButton.addEventListener("click", () => withButton(closeButton, msg, async () => {
    if (!window.confirm("Close this session? No more procedures can be run in it.")) return;
    await api.post(`/sessions/${sessionId}/close`, {});
    await load();
  }));
  const stepper = h("ol", { class: "stepper", "aria-label": "Session steps" });
  const stepButtons = steps.map((step, i) => {
    const note = h("span", { class: "step-note" });
    const icon = h("span", { class: "step-icon", "aria-hidden": "true" });
    const b = h("button", { type: "button", class: "step", id: `step-${step.id}`,
      "aria-controls": `panel-${step.id}` }, icon, h("span", { class: "step-title" }, `${i + 1}. ${step.title}`),
    note);
    b.addEventListener("click", () => { userPicked = true; select(step.id); });
    stepper.append(h("li", {}, b));
    return { step, b, note, icon };
  });
  const stepBox = h("section", { class: "card step-panel", "aria-live": "polite" });

  main.append(
    h("div", { class: "page-head" }, title, h("span", { class: "session-who" }, "for ", participantLink),
      closeButton),
    msg, stepper, h("div", { class: "session-grid" }, stepBox, panel.el));
  panel.show();

  function select(id) {
    selected = id;
    const step = steps.find((s) => s.id === id);
    for (const sb of stepButtons) {
      if (sb.step.id === id) sb.b.setAttribute("aria-current", "step");
      else sb.b.removeAttribute("aria-current");
    }
    stepBox.id = `panel-${id}`;
    stepBox.replaceChildren(h("h2", {}, step.title), step.el);
  }

  function updateAll() {
    let firstOpen = null;
    let running = null;
    for (const sb of stepButtons) {
      const st = sb.step.state(state);
      sb.b.dataset.status = st.status;
      sb.icon.textContent = STATUS_ICON[st.status] || "";
      sb.note.textContent = st.note || st.status;
      sb.b.setAttribute("aria-label", `${sb.step.title}: ${st.status}${st.note ? `, ${st.note}` : ""}`);
      if (!firstOpen && st.status === "available") firstOpen = sb.step.id;
      if (st.status === "running") running = sb.step.id;
      sb.step.update(state);
    }
    // Follow the procedure while one runs; otherwise go to the next open step unless the user chose one.
    const target = running || (!userPicked && firstOpen) || selected || firstOpen || steps[0].id;
    if (target !== selected) select(target);
  }

  async function load() {
    try {
      const [s, trials] = await Promise.all([
        api.get(`/sessions/${sessionId}`),
        api.get(`/trials${query({ session_id: sessionId, limit: 500 })}`),
      ]);
      session = s;
      build(list(trials));
    } catch (err) {
      message(msg, err.detail || err.message, "error");
    }
  }

  function build(trials) {
    const station = stationStatus();
    trials.sort((a, b) => a.id - b.id);
    const running = trials.filter((t) => t.status === "running").at(-1);
    const virtual = session.device === "virtual";
    const model = modelFrom(session);
    const toleratedMax = session.tolerated_max ?? null;
    const active = running ? {
      trial_id: running.id, kind: running.kind,
      duration_s: running.parameters && (running.parameters.duration_s ?? running.parameters.planned_duration_s),
    } : null;
    state = {
      session, trials, model, active, station, virtual, toleratedMax,
      checklistOk: virtual || Boolean(session.checklist_confirmed_at),
      closed: session.status === "closed",
      unit: station.unit || (virtual ? "%" : ""),
      stationBlocked: station.state === "estop" ? "The E-stop is latched: release it (top bar) first."
        : station.state === "fault" ? `Station fault: ${station.fault_reason || "see the top bar"}.` : "",
      // A start the station refused ran nothing: the step shows the last trial that ran (the refusal's
      // sentence was shown when it was refused, and the trial list keeps it).
      lastOf: (kind) => trials.filter((t) => t.kind === kind && t.status !== "refused").at(-1) || null,
    };
    title.textContent = `Session #${sessionId} (${virtual ? "virtual participant" : "REAL devices"}` +
      `${state.closed ? ", closed" : ""})`;
    closeButton.disabled = state.closed || Boolean(active);
    const fMax = model ? modelFmax(model) * 1.2 : 30;
    const stimMax = toleratedMax ? toleratedMax * 1.1 : 100;
    panel.setActive(active, { forceMax: fMax, stimMax });
    updateAll();
  }

  const stream = new LiveStream(sessionId, {
    onSamples: (samples) => panel.onSamples(samples),
    onGap: (gap) => panel.onGap(gap),
    onEvent: (event) => {
      panel.onEvent(event, stationStatus().period_s);
      if (["procedure_started", "procedure_finished", "procedure_aborted", "fault", "estop", "release"]
        .includes(event.kind)) load();
      if (event.kind === "procedure_aborted" || event.kind === "fault") {
        message(msg, `${event.kind === "fault" ? "Fault" : "Procedure aborted"}: ${event.reason || ""}`,
          "warning");
      }
    },
  });
  // Station state changes (e-stop, fault, release) change what is valid.
  const offStatus = onStatus(() => {
    if (state && (state.station.state !== stationStatus().state)) build(state.trials);
  });
  // While a procedure runs, the trial list is re-read each second in case an event was missed.
  const timer = setInterval(() => { if (state && state.active) load(); }, 1000);
  await load();

  return () => {
    clearInterval(timer);
    offStatus();
    stream.close();
    panel.destroy();
    for (const step of steps) step.destroy?.();
  };
}
