// The always-visible station bar: SIMULATED/REAL, the station's state (idle / STIMULATING with the present
// intensity / fault with its reason / E-STOP latched), the loop timing, and the emergency stop.
// State is shown with text and an icon as well as a colour (Okabe-Ito palette, colour-blind safe).

import { api, postEstop } from "./api.js";

export const ESTOP_KEY = "Escape";
const POLL_MS = 500;

const STATE_VIEW = {
  idle: { icon: "●", cls: "state-idle", text: () => "Idle: no stimulation" },
  stimulating: { icon: "⚡", cls: "state-stimulating", text: (s) => `STIMULATING ${intensityText(s)}` },
  fault: { icon: "⚠", cls: "state-fault", text: (s) => `FAULT: ${s.fault_reason || "reason not given"}` },
  estop: { icon: "■", cls: "state-estop", text: () => "E-STOP latched: stimulation is off" },
  unknown: { icon: "?", cls: "state-unknown", text: (s) => s.note || "Station state unknown" },
};

let current = { state: "unknown" };
let loggedIn = false;
const listeners = new Set();

function intensityText(s) {
  const value = typeof s.intensity === "number" ? s.intensity.toFixed(1) : "?";
  return `at ${value} ${s.unit || ""}`.trim();
}

// The runtime's status as GET /api/runtime gives it; tolerant of a nested "station" object.
export function normaliseStatus(raw) {
  const s = raw && raw.station ? { ...raw, ...raw.station } : { ...(raw || {}) };
  let state = String(s.state || "unknown").toLowerCase().replace("-", "");
  if (state === "e_stop" || state === "estopped") state = "estop";
  if (s.estop_latched) state = "estop";
  if (!STATE_VIEW[state]) state = "unknown";
  return {
    ...s,
    state,
    intensity: s.intensity ?? s.stimulation ?? null,
    unit: s.unit || (s.limits && s.limits.unit) || "",
    fault_reason: s.fault_reason || s.reason || s.error || null,
    // The open session's devices; with none open, what the station is configured with.
    virtual: s.is_virtual ?? s.virtual ?? (s.devices === "virtual" ? true : s.devices === "serial" ? false
      : undefined),
  };
}

export function stationStatus() {
  return current;
}

export function onStatus(fn) {
  listeners.add(fn);
  return () => listeners.delete(fn);
}

export function applyStatus(raw) {
  current = normaliseStatus(raw);
  const view = STATE_VIEW[current.state];
  const box = document.getElementById("station-state");
  box.className = `station-state ${view.cls}`;
  box.dataset.state = current.state;
  box.querySelector(".state-icon").textContent = view.icon;
  box.querySelector(".state-text").textContent = view.text(current);

  const kind = document.getElementById("devices-kind");
  if (current.virtual === true) {
    kind.textContent = "SIMULATED devices";
    kind.className = "badge devices-kind devices-simulated";
  } else if (current.virtual === false) {
    kind.textContent = "REAL devices";
    kind.className = "badge devices-kind devices-real";
  }
  showLatchButtons();
  const loop = current.loop;
  if (loop && loop.lateness_ms) {
    const p99 = loop.lateness_ms.p99;
    const max = loop.lateness_ms.max;
    const overruns = loop.overruns;
    document.getElementById("loop-timing").textContent =
      `Control loop: lateness p99 ${num(p99)} ms, max ${num(max)} ms, overruns ${overruns ?? "–"}`;
  }
  for (const fn of listeners) fn(current);
}

function num(v) {
  return typeof v === "number" ? v.toFixed(2) : "–";
}

async function poll() {
  try {
    applyStatus(await api.get("/runtime", { quiet401: true }));
  } catch (err) {
    if (err.status === 401) {
      // Logged out, the station's state is not shown, except an E-stop this page has latched: that
      // stays on screen until someone logs in and sees the real state.
      if (current.state !== "estop") {
        applyStatus({ state: "unknown", note: "Station state shown after log-in (the E-stop works anyway)" });
      }
    } else {
      applyStatus({ state: "unknown", note: `Station not answering: ${err.detail || err.message}` });
    }
  }
}

export function setLoggedIn(value) {
  loggedIn = value;
  showLatchButtons();
}

// A latched E-stop is released; a fault is cleared (once its cause is gone) without any E-stop.
function showLatchButtons() {
  document.getElementById("estop-release").hidden = !(current.state === "estop" && loggedIn);
  document.getElementById("fault-clear").hidden = !(current.state === "fault" && loggedIn);
}

export async function emergencyStop(source) {
  const button = document.getElementById("estop");
  button.classList.add("pressed");
  try {
    const result = await postEstop(source);
    // Show E-STOP at once; the next poll confirms it from the runtime.
    applyStatus(result && result.state ? result : { ...current, state: "estop", intensity: 0 });
  } catch (err) {
    showBanner(`E-STOP REQUEST FAILED (${err.detail || err.message}). Use the stimulator's own ` +
      "emergency switch now.", "error");
  } finally {
    setTimeout(() => button.classList.remove("pressed"), 400);
    poll();
  }
}

export function showBanner(text, kind = "info") {
  const banner = document.getElementById("banner");
  banner.textContent = text;
  banner.className = `banner banner-${kind}`;
  banner.hidden = !text;
}

async function release() {
  const ok = window.confirm("Release the emergency stop? Stimulation stays off until a procedure is " +
    "started again.");
  if (!ok) return;
  try {
    await api.post("/estop/release", {});
    showBanner("");
  } catch (err) {
    showBanner(`The E-stop was not released: ${err.detail || err.message}`, "error");
  }
  poll();
}

async function clearFault() {
  const ok = window.confirm(`Clear the fault? Cause: ${current.fault_reason || "not given"}. The station ` +
    "checks that the cause is gone; stimulation stays off until a procedure is started again.");
  if (!ok) return;
  try {
    await api.post("/runtime/clear-fault", {});
    showBanner("");
  } catch (err) {
    showBanner(`The fault was not cleared: ${err.detail || err.message}`, "error");
  }
  poll();
}

export function startStation() {
  const button = document.getElementById("estop");
  button.addEventListener("click", () => emergencyStop("button"));
  // One key from anywhere, even inside a text field or a dialog: capture phase, before anything else.
  window.addEventListener("keydown", (ev) => {
    if (ev.key === ESTOP_KEY && !ev.repeat) {
      ev.preventDefault();
      emergencyStop("key");
    }
  }, { capture: true });
  document.getElementById("estop-release").addEventListener("click", release);
  document.getElementById("fault-clear").addEventListener("click", clearFault);
  poll();
  setInterval(() => {
    if (!document.hidden) poll();
  }, POLL_MS);
}

export { poll as refreshStation };
