// Admin: the audit log (GET /api/audit), newest first, paged.

import { api, query } from "../api.js";
import { fmtTime, h, message, table } from "../dom.js";

const PAGE = 50;
const list = (page) => (Array.isArray(page) ? page : (page && (page.items || page.events)) || []);

export async function render(main) {
  const box = h("div", { id: "audit-list" });
  const msg = h("p", { class: "msg" });
  const action = h("input", { type: "search", name: "action", placeholder: "filter by action, e.g. estop",
    "aria-label": "Filter by action" });
  const prev = h("button", { type: "button", class: "btn btn-small" }, "Newer");
  const next = h("button", { type: "button", class: "btn btn-small" }, "Older");
  let offset = 0;

  async function load() {
    try {
      const rows = list(await api.get(`/audit${query({ limit: PAGE, offset, action: action.value.trim() })}`));
      prev.disabled = offset === 0;
      next.disabled = rows.length < PAGE;
      box.replaceChildren(table([
        { label: "When", render: (e) => fmtTime(e.at) },
        { label: "Who", render: (e) => e.username || "–" },
        { label: "Action", render: (e) => e.action },
        { label: "Target", render: (e) => e.target || "–" },
        { label: "Details", render: (e) => (e.details && Object.keys(e.details).length
          ? h("code", {}, JSON.stringify(e.details)) : "–") },
        { label: "From", render: (e) => e.ip || "–" },
      ], rows, { caption: `Audit log, entries ${offset + 1}–${offset + rows.length}`, empty: "No entries." }));
    } catch (err) {
      message(msg, err.detail || err.message, "error");
    }
  }
  let timer = null;
  action.addEventListener("input", () => { clearTimeout(timer); timer = setTimeout(() => { offset = 0; load(); }, 250); });
  prev.addEventListener("click", () => { offset = Math.max(0, offset - PAGE); load(); });
  next.addEventListener("click", () => { offset += PAGE; load(); });
  main.append(h("div", { class: "page-head" }, h("h1", {}, "Audit log")),
    h("div", { class: "toolbar" }, action, prev, next), msg, box);
  await load();
  return () => clearTimeout(timer);
}
