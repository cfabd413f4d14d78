// API tokens for automation (GET/POST /api/auth/tokens, DELETE /api/auth/tokens/{id}); a new token is
// shown once, then only its prefix.

import { api } from "../api.js";
import { field, fmtTime, h, message, table, withButton } from "../dom.js";

const list = (page) => (Array.isArray(page) ? page : (page && (page.items || page.tokens)) || []);

export async function render(main) {
  const box = h("div", { id: "token-list" });
  const msg = h("p", { class: "msg" });
  const secret = h("div", { id: "new-token", "aria-live": "polite" });
  const name = h("input", { name: "name", required: true, maxlength: 100, placeholder: "e.g. analysis script" });
  const submit = h("button", { type: "submit", class: "btn btn-primary" }, "Create token");
  const form = h("form", { class: "card", "aria-label": "New API token" }, h("h2", {}, "New API token"),
    field("Name", name, "What the token is for."), submit, secret);
  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    withButton(submit, msg, async () => {
      const created = await api.post("/auth/tokens", { name: name.value.trim() });
      const token = created.token || created.secret;
      secret.replaceChildren(h("p", { class: "msg msg-warning" },
        "Copy the token now: it is shown only once. Send it as 'Authorization: Bearer <token>'."),
      h("code", { class: "token", tabindex: 0 }, token));
      form.reset();
      await load();
    });
  });

  async function load() {
    const tokens = list(await api.get("/auth/tokens"));
    box.replaceChildren(table([
      { label: "Name", render: (t) => t.name },
      { label: "Prefix", render: (t) => h("code", {}, t.prefix || "") },
      { label: "Owner", render: (t) => t.username || (t.user_id != null ? `user #${t.user_id}` : "–") },
      { label: "Created", render: (t) => fmtTime(t.created_at) },
      { label: "Last used", render: (t) => fmtTime(t.last_used_at) },
      { label: "", render: (t) => {
        if (t.revoked_at) return `revoked ${fmtTime(t.revoked_at)}`;
        const b = h("button", { type: "button", class: "btn btn-small" }, "Revoke");
        b.addEventListener("click", () => withButton(b, msg, async () => {
          await api.del(`/auth/tokens/${t.id}`);
          message(msg, `Token ${t.name} revoked.`, "ok");
          await load();
        }));
        return b;
      } },
    ], tokens, { caption: "API tokens", empty: "No tokens." }));
  }

  main.append(h("div", { class: "page-head" }, h("h1", {}, "API tokens")), form, msg, box);
  try { await load(); } catch (err) { message(msg, err.detail || err.message, "error"); }
}
