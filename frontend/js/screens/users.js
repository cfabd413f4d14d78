// Admin: users and roles (GET/POST /api/users, PATCH /api/users/{id}).

import { api } from "../api.js";
import { field, fmtTime, h, message, table, withButton } from "../dom.js";

const list = (page) => (Array.isArray(page) ? page : (page && (page.items || page.users)) || []);

export async function render(main, params, ctx) {
  const box = h("div", { id: "user-list" });
  const msg = h("p", { class: "msg" });
  const username = h("input", { name: "username", required: true, autocomplete: "off" });
  const password = h("input", { name: "password", type: "password", required: true, minlength: 12,
    autocomplete: "new-password" });
  const role = h("select", { name: "role" }, h("option", { value: "clinician" }, "clinician"),
    h("option", { value: "admin" }, "admin"));
  const submit = h("button", { type: "submit", class: "btn btn-primary" }, "Create user");
  const form = h("form", { class: "card", "aria-label": "New user" }, h("h2", {}, "New user"),
    h("div", { class: "grid-3" }, field("User name", username), field("Password", password,
      "At least 12 characters, not a common password."), field("Role", role)), submit);
  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    withButton(submit, msg, async () => {
      await api.post("/users", { username: username.value.trim(), password: password.value, role: role.value });
      message(msg, `User ${username.value} created.`, "ok");
      form.reset();
      await load();
    });
  });

  async function change(user, body, what) {
    try {
      await api.patch(`/users/${user.id}`, body);
      message(msg, `${user.username}: ${what}.`, "ok");
      await load();
    } catch (err) {
      message(msg, err.detail || err.message, "error");
    }
  }

  async function load() {
    const users = list(await api.get("/users"));
    box.replaceChildren(table([
      { label: "User", render: (u) => u.username },
      { label: "Role", render: (u) => {
        const sel = h("select", { "aria-label": `Role of ${u.username}`, disabled: u.id === ctx.user.id },
          ["clinician", "admin"].map((r) => h("option", { value: r, selected: u.role === r }, r)));
        sel.addEventListener("change", () => change(u, { role: sel.value }, `role ${sel.value}`));
        return sel;
      } },
      { label: "Active", render: (u) => {
        const b = h("button", { type: "button", class: "btn btn-small", disabled: u.id === ctx.user.id },
          u.is_active === false ? "Re-activate" : "Deactivate");
        b.addEventListener("click", () => change(u, { is_active: u.is_active === false },
          u.is_active === false ? "re-activated" : "deactivated"));
        return h("span", {}, u.is_active === false ? "no " : "yes ", b);
      } },
      { label: "Created", render: (u) => fmtTime(u.created_at) },
      { label: "Last log-in", render: (u) => fmtTime(u.last_login_at) },
    ], users, { caption: "Users" }));
  }

  main.append(h("div", { class: "page-head" }, h("h1", {}, "Users")), form, msg, box);
  try { await load(); } catch (err) { message(msg, err.detail || err.message, "error"); }
}
