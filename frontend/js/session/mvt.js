// Step 3: the max-voltage test. The stimulation climbs a staircase (shown live) until the participant asks
// to stop (the large button in the live panel marks the tolerance) or the test's ceiling is reached.

import { api } from "../api.js";
import { field, fmt, h, message, withButton } from "../dom.js";

export function create({ sessionId, reload }) {
  const start = h("input", { type: "number", name: "start", min: 0, step: "any", placeholder: "default" });
  const step = h("input", { type: "number", name: "step", min: 0, step: "any", placeholder: "default" });
  const hold = h("input", { type: "number", name: "step_duration_s", min: 0, step: "any",
    placeholder: "default" });
  const ceiling = h("input", { type: "number", name: "ceiling", min: 0, step: "any", placeholder: "default" });
  const go = h("button", { type: "button", id: "mvt-start", class: "btn btn-primary" },
    "Start max-voltage test");
  const result = h("p", { id: "mvt-result", class: "result" });
  const why = h("p", { class: "msg" });
  const msg = h("p", { class: "msg" });
  go.addEventListener("click", () => withButton(go, msg, async () => {
    const body = {};
    for (const [k, input] of [["start", start], ["step", step], ["step_duration_s", hold],
      ["ceiling", ceiling]]) if (input.value !== "") body[k] = Number(input.value);
    await api.post(`/sessions/${sessionId}/max-voltage-test`, body);
    await reload();
  }));
  const el = h("div", {},
    h("p", {}, "The stimulation rises in steps. Tell the participant to say stop as soon as it is " +
      "uncomfortable, and press the large ", h("strong", {}, "Participant asks to stop"),
      " button below at once: the level reached is their tolerated maximum."),
    h("details", {}, h("summary", {}, "Staircase settings (optional)"),
      h("div", { class: "grid-2" }, field("First level", start), field("Step", step),
        field("Hold per level (s)", hold), field("Test ceiling", ceiling))),
    go, why, result, msg);

  return {
    id: "mvt",
    title: "Max-voltage test",
    el,
    state(s) {
      if (!s.checklistOk) return { status: "locked", note: "confirm the checklist first" };
      if (s.active && s.active.kind === "max_voltage_test") return { status: "running", note: "climbing" };
      if (s.toleratedMax != null) return { status: "done", note: `tolerated ${fmt(s.toleratedMax, 1)}` };
      return { status: "available", note: "find the tolerated maximum" };
    },
    update(s) {
      const reason = s.closed ? "The session is closed."
        : !s.checklistOk ? "Confirm the checklist first."
          : s.active ? "Another procedure is running."
            : s.stationBlocked ? s.stationBlocked : "";
      go.disabled = Boolean(reason);
      message(why, reason, "info");
      const last = s.lastOf("max_voltage_test");
      if (s.toleratedMax != null) {
        message(result, `Tolerated maximum for this session: ${fmt(s.toleratedMax, 1)} ${s.unit}` +
          (last ? ` (trial #${last.id}, ${last.status})` : "") + ".", "ok");
      } else if (last && last.status !== "running") {
        message(result, `The last test (trial #${last.id}) ended ${last.status}` +
          (last.reason ? `: ${last.reason}` : "") + ". Run it again to set the tolerated maximum.", "warning");
      } else {
        message(result, "");
      }
    },
  };
}
