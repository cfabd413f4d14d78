// Step 2: devices connected and checked: which devices, the live force reading, tare, and the session's
// limits (clinician's cap on stimulation, force cap, maximum stimulation time).

import { api } from "../api.js";
import { field, fmt, h, message, withButton } from "../dom.js";
import { stationStatus } from "../station.js";

export function create({ sessionId, reload, panel }) {
  const devices = h("p", { id: "devices-summary" }, "–");
  const reading = h("output", { id: "sensor-reading", class: "big-reading", "aria-live": "off" }, "– N");
  const tare = h("button", { type: "button", id: "tare", class: "btn btn-primary" }, "Tare the force sensor");
  const cap = h("input", { type: "number", name: "clinician_cap", min: 0, step: "any", id: "limit-cap" });
  const forceCap = h("input", { type: "number", name: "force_cap_n", min: 0, step: "any", id: "limit-force" });
  const maxTime = h("input", { type: "number", name: "max_stimulation_s", min: 0, step: "any",
    id: "limit-time" });
  const saveLimits = h("button", { type: "submit", class: "btn btn-secondary" }, "Save limits");
  const msg = h("p", { class: "msg" });
  const limitsForm = h("form", { "aria-label": "Limits" },
    h("div", { class: "grid-3" },
      field("Clinician's cap on stimulation", cap, "device units; empty: no extra cap"),
      field("Force cap (N)", forceCap, "measured force above it stops stimulation"),
      field("Max stimulation time (s)", maxTime, "per session")),
    saveLimits);
  limitsForm.addEventListener("submit", (ev) => {
    ev.preventDefault();
    withButton(saveLimits, msg, async () => {
      const num = (input) => (input.value === "" ? null : Number(input.value));
      await api.post(`/sessions/${sessionId}/limits`, {
        clinician_cap: num(cap), force_cap_n: num(forceCap), max_stimulation_s: num(maxTime) });
      message(msg, "Limits saved.", "ok");
      await reload();
    });
  });
  let tared = false;
  tare.addEventListener("click", () => withButton(tare, msg, async () => {
    await api.post(`/sessions/${sessionId}/tare`, {});
    tared = true;
    message(msg, "Sensor tared: the present force is the new zero.", "ok");
    await reload();
  }));
  const el = h("div", {}, devices,
    h("div", { class: "reading-row" }, h("span", {}, "Force sensor now: "), reading), tare,
    h("h3", {}, "Limits"), limitsForm, msg);

  const timer = setInterval(() => {
    const sample = panel.lastSample();
    const station = stationStatus();
    const f = sample ? sample.force_n : station.force_n;
    reading.textContent = typeof f === "number" ? `${fmt(f, 2)} N` : "– N (no reading yet)";
  }, 200);

  return {
    id: "devices",
    title: "Devices and sensor",
    el,
    destroy: () => clearInterval(timer),
    state(s) {
      if (!s.checklistOk) return { status: "locked", note: "confirm the checklist first" };
      return tared ? { status: "done", note: "sensor tared" }
        : { status: "available", note: "check the live reading; tare" };
    },
    update(s) {
      const st = s.station || {};
      devices.textContent = s.virtual
        ? "SIMULATED: a virtual participant with a virtual stimulator and force sensor; nothing reaches a person."
        : `REAL devices: ${st.stimulator_kind || st.stimulator || "stimulator"} and ` +
          `${st.sensor_kind || st.force_sensor || "force sensor"}`;
      const limits = s.session.limits || {};
      if (document.activeElement?.form !== limitsForm) {
        cap.value = limits.clinician_cap ?? "";
        forceCap.value = limits.force_cap_n ?? "";
        maxTime.value = limits.max_stimulation_s ?? "";
      }
      const busy = Boolean(s.active) || s.closed || !s.checklistOk;
      tare.disabled = busy;
      saveLimits.disabled = s.closed;
    },
  };
}
