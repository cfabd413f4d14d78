// Participants: a searchable list, and create/edit of the pseudonymous record (code, a few clinical
// fields, notes). Identity data is never shown here.

import { api, query } from "../api.js";
import { field, fmtTime, h, message, table, withButton } from "../dom.js";

export function participantForm(initial, onSaved) {
  const p = initial || {};
  const code = h("input", { name: "code", required: true, maxlength: 64, value: p.code || "",
    autocomplete: "off" });
  const side = h("select", { name: "side" },
    [["", "not recorded"], ["left", "left"], ["right", "right"]].map(([v, label]) =>
      h("option", { value: v, selected: (p.side || "") === v }, label)));
  const birthYear = h("input", { name: "birth_year", type: "number", min: 1900, max: 2100, step: 1,
    value: p.birth_year ?? "" });
  const condition = h("input", { name: "condition", value: p.condition || "" });
  const notes = h("textarea", { name: "notes", rows: 3 }, p.notes || "");
  const msg = h("p", { class: "msg" });
  const submit = h("button", { type: "submit", class: "btn btn-primary" },
    p.id ? "Save changes" : "Create participant");
  const form = h("form", { class: "card", "aria-label": p.id ? "Edit participant" : "New participant" },
    h("h2", {}, p.id ? `Edit ${p.code}` : "New participant"),
    h("div", { class: "grid-2" },
      field("Pseudonymous code", code, "No names: a code such as P07."),
      field("Stimulated side", side),
      field("Birth year", birthYear),
      field("Condition", condition, "e.g. post-stroke, spinal cord injury, healthy volunteer")),
    field("Notes", notes),
    submit, msg);
  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    withButton(submit, msg, async () => {
      const body = {
        code: code.value.trim(),
        side: side.value || null,
        birth_year: birthYear.value ? Number(birthYear.value) : null,
        condition: condition.value.trim() || null,
        notes: notes.value,
      };
      const saved = p.id ? await api.patch(`/participants/${p.id}`, body)
        : await api.post("/participants", body);
      message(msg, p.id ? "Saved." : `Created ${saved.code}.`, "ok");
      onSaved(saved);
    });
  });
  return { form, focus: () => code.focus() };
}

function items(page) {
  return Array.isArray(page) ? page : (page && (page.items || page.participants || page.results)) || [];
}

export async function render(main, params, ctx) {
  const search = h("input", { type: "search", name: "q", value: params.get("q") || "",
    placeholder: "code, condition or notes", "aria-label": "Search participants" });
  const listBox = h("div", { id: "participant-list", "aria-live": "polite" });
  const newButton = h("button", { type: "button", class: "btn btn-primary" }, "New participant");
  const formBox = h("div");
  const msg = h("p", { class: "msg" });

  async function load() {
    try {
      const page = await api.get(`/participants${query({ search: search.value.trim(), limit: 200 })}`);
      const rows = items(page);
      listBox.replaceChildren(table([
        { label: "Code", render: (r) => h("a", { href: `#/participants/${r.id}` }, r.code) },
        { label: "Side", render: (r) => r.side || "–" },
        { label: "Birth year", render: (r) => r.birth_year ?? "–" },
        { label: "Condition", render: (r) => r.condition || "–" },
        { label: "Last change", render: (r) => fmtTime(r.updated_at || r.created_at) },
      ], rows, { caption: `${rows.length} participant${rows.length === 1 ? "" : "s"}`,
        empty: search.value ? "No participant matches." : "No participants yet: create one." }));
    } catch (err) {
      message(msg, err.detail || err.message, "error");
    }
  }

  let timer = null;
  search.addEventListener("input", () => {
    clearTimeout(timer);
    timer = setTimeout(load, 200);
  });
  newButton.addEventListener("click", () => {
    const { form, focus } = participantForm(null, (saved) => ctx.go(`#/participants/${saved.id}`));
    formBox.replaceChildren(form);
    focus();
  });

  main.append(
    h("div", { class: "page-head" }, h("h1", {}, "Participants"), newButton),
    formBox,
    h("div", { class: "toolbar" }, search),
    msg, listBox);
  await load();
  search.focus();
  return () => clearTimeout(timer);
}
