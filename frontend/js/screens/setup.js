// First-run setup: create the first administrator (POST /api/auth/setup works once only).

import { api, setCsrfToken } from "../api.js";
import { field, h, message, withButton } from "../dom.js";
import { showBanner } from "../station.js";

// The server's rule (api/auth/passwords.py): at least 12 characters, not a common password.
const MIN_PASSWORD = 12;

export async function render(main, params, ctx) {
  const username = h("input", { name: "username", autocomplete: "username", required: true,
    pattern: "[A-Za-z0-9_.@-]+" });
  // The server prints a one-time link /#/setup?token=... when it starts without any user.
  const token = h("input", { name: "token", required: true, value: params.get("token") || "",
    autocomplete: "off" });
  const tokenField = field("Setup token", token, "From the one-time link fesdash serve printed at start-up.");
  tokenField.hidden = Boolean(params.get("token"));
  const password = h("input", { name: "password", type: "password", autocomplete: "new-password",
    required: true, minlength: MIN_PASSWORD });
  const repeat = h("input", { name: "repeat", type: "password", autocomplete: "new-password", required: true });
  const msg = h("p", { class: "msg" });
  const submit = h("button", { type: "submit", class: "btn btn-primary" }, "Create administrator");
  const form = h("form", { class: "card narrow", "aria-labelledby": "setup-title" },
    h("h1", { id: "setup-title" }, "First-run setup"),
    h("p", {}, "No user exists yet. Create the first administrator; they can then add clinicians."),
    tokenField,
    field("User name", username, "Letters, digits and _ . @ -"),
    field("Password", password, `At least ${MIN_PASSWORD} characters, not a common password.`),
    field("Repeat the password", repeat),
    submit, msg);
  form.addEventListener("submit", (ev) => {
    ev.preventDefault();
    if (password.value !== repeat.value) {
      message(msg, "The two passwords differ.", "error");
      repeat.focus();
      return;
    }
    withButton(submit, msg, async () => {
      const body = { token: token.value.trim(), username: username.value, password: password.value };
      // Setup logs the new administrator in at once.
      const result = await api.post("/auth/setup", body, { quiet401: true });
      setCsrfToken(result && (result.csrf_token || result.csrf));
      await ctx.refreshUser();
      showBanner("Administrator created. Add clinicians under Users.", "info");
      ctx.go("#/participants");
    });
  });
  main.append(form);
  username.focus();
}
