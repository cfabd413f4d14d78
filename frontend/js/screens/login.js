// Log-in. After a log-in the user goes back to where they were (?next=), e.g. the running session.

import { api, setCsrfToken } from "../api.js";
import { field, h, message, withButton } from "../dom.js";
import { showBanner } from "../station.js";

export async function needsSetup() {
  try {
    const status = await api.get("/auth/setup", { quiet401: true });
    return Boolean(status && (status.needed ?? status.setup_needed ?? status.required));
  } catch {
    return false;
  }
}

export async function render(main, params, ctx) {
  if (ctx.user) {
    ctx.go(`#${params.get("next") || "/participants"}`);
    return;
  }
  if (await needsSetup()) {
    ctx.go("#/setup");
    return;
  }
  const username = h("input", { name: "username", autocomplete: "username", required: true });
  const password = h("input", { name: "password", type: "password", autocomplete: "current-password",
    required: true });
  const msg = h("p", { class: "msg" });
  const submit = h("button", { type: "submit", class: "btn btn-primary" }, "Log in");
  const form = h("form", { class: "card narrow", "aria-labelledby": "login-title" },
    h("h1", { id: "login-title" }, "Log in"),
    field("User name", username),
    field("Password", password),
    submit, msg);
  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    withButton(submit, msg, async () => {
      const result = await api.post("/auth/login", { username: username.value, password: password.value },
        { quiet401: true });
      setCsrfToken(result && (result.csrf_token || result.csrf));
      await ctx.refreshUser();
      if (!ctx.user) throw new Error("Logged in, but the server does not know the user: try again.");
      showBanner("");
      ctx.go(`#${params.get("next") || "/participants"}`);
    });
  });
  main.append(form);
  username.focus();
}
