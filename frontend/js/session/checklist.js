// Step 1: the checklist (contraindications, consent, electrode placement). Required before stimulation on
// real devices; shown but not required on a virtual participant (DESIGN.md section 3).

import { api } from "../api.js";
import { fmtTime, h, message, withButton } from "../dom.js";

export const CHECKLIST_ITEMS = [
  ["contraindications", "No contraindications (pacemaker or other implant, epilepsy, pregnancy, broken or " +
    "irritated skin at the electrodes, thrombosis, cancer in the area) have been found."],
  ["consent", "The participant has been informed and has given consent to this session."],
  ["electrode_placement", "Electrodes are placed on the biceps (motor point) and the arm is fixed to the " +
    "force sensor as in the protocol."],
];

export function create({ sessionId, reload }) {
  const boxes = CHECKLIST_ITEMS.map(([key, label]) => {
    const input = h("input", { type: "checkbox", id: `check-${key}`, name: key });
    return { key, input, row: h("div", { class: "check" }, input, h("label", { for: input.id }, label)) };
  });
  const confirm = h("button", { type: "button", id: "checklist-confirm", class: "btn btn-primary" },
    "Confirm checklist");
  const status = h("p", { class: "msg" });
  const msg = h("p", { class: "msg" });
  const update = () => { confirm.disabled = !boxes.every((b) => b.input.checked) || confirm.dataset.done === "1"; };
  for (const b of boxes) b.input.addEventListener("change", update);
  confirm.addEventListener("click", () => withButton(confirm, msg, async () => {
    const body = { confirmed: true, items: Object.fromEntries(boxes.map((b) => [b.key, b.input.checked])) };
    await api.post(`/sessions/${sessionId}/checklist`, body);
    await reload();
  }));
  const el = h("div", {}, h("fieldset", {}, h("legend", {}, "Before any stimulation"),
    boxes.map((b) => b.row)), confirm, status, msg);

  return {
    id: "checklist",
    title: "Checklist",
    el,
    state(s) {
      const done = Boolean(s.session.checklist_confirmed_at);
      if (done) return { status: "done", note: `confirmed ${fmtTime(s.session.checklist_confirmed_at)}` };
      return s.virtual ? { status: "available", note: "shown; not required on a virtual participant" }
        : { status: "available", note: "required before stimulation" };
    },
    update(s) {
      const done = Boolean(s.session.checklist_confirmed_at);
      const saved = (s.session.checklist && s.session.checklist.items) || {};
      for (const b of boxes) {
        if (done) b.input.checked = saved[b.key] !== false;
        b.input.disabled = done || s.closed;
      }
      confirm.dataset.done = done ? "1" : "0";
      update();
      if (s.closed) confirm.disabled = true;
      message(status, done ? `Checklist confirmed ${fmtTime(s.session.checklist_confirmed_at)}.`
        : s.virtual ? "Virtual participant: the checklist is shown for training and not required."
          : "Real devices: no stimulation until the checklist is confirmed.", done ? "ok" : "info");
    },
  };
}
