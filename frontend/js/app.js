// The dashboard's entry point: the hash router, who is logged in, and the always-visible station bar.
// One module per screen under screens/ and session/; each exports render(main, params, ctx) and may
// return a cleanup function that runs when the user leaves the screen.

import { api, setCsrfToken } from "./api.js";
import { setLoggedIn, showBanner, startStation } from "./station.js";

const ROUTES = [
  { path: /^\/login$/, module: "./screens/login.js", public: true },
  { path: /^\/setup$/, module: "./screens/setup.js", public: true },
  { path: /^\/participants$/, module: "./screens/participants.js" },
  { path: /^\/participants\/(\d+)$/, module: "./screens/participant.js", keys: ["id"] },
  { path: /^\/sessions\/(\d+)$/, module: "./session/session.js", keys: ["id"] },
  { path: /^\/trials\/(\d+)$/, module: "./screens/review.js", keys: ["id"] },
  { path: /^\/admin\/users$/, module: "./screens/users.js", role: "admin" },
  { path: /^\/admin\/tokens$/, module: "./screens/tokens.js" },
  { path: /^\/admin\/audit$/, module: "./screens/audit.js", role: "admin" },
];

const ctx = {
  user: null,
  go(hash) {
    if (location.hash === hash) route();
    else location.hash = hash;
  },
  async refreshUser() {
    try {
      ctx.user = await api.get("/auth/me", { quiet401: true });
    } catch {
      ctx.user = null;
    }
    showUser();
    return ctx.user;
  },
  loggedOut(reason) {
    ctx.user = null;
    setCsrfToken(null);
    showUser();
    if (reason) showBanner(reason, "warning");
  },
};

let cleanup = null;

function showUser() {
  const who = document.getElementById("who");
  const nav = document.getElementById("main-nav");
  const logout = document.getElementById("logout");
  const user = ctx.user;
  setLoggedIn(Boolean(user));
  if (user) {
    who.textContent = `Logged in: ${user.username} (${user.role})`;
    nav.hidden = false;
    for (const link of nav.querySelectorAll("[data-role]")) link.hidden = user.role !== link.dataset.role;
  } else {
    who.textContent = "Not logged in";
    nav.hidden = true;
  }
  logout.hidden = !user;
}

function currentPath() {
  const hash = location.hash.replace(/^#/, "") || "/participants";
  const [path, search] = hash.split("?");
  return { path, params: new URLSearchParams(search || "") };
}

async function route() {
  const { path, params } = currentPath();
  const match = ROUTES.map((r) => ({ r, m: r.path.exec(path) })).find((x) => x.m);
  if (!match) {
    ctx.go("#/participants");
    return;
  }
  const { r, m } = match;
  if (!r.public && !ctx.user) {
    ctx.go(`#/login?next=${encodeURIComponent(path)}`);
    return;
  }
  if (r.role && ctx.user.role !== r.role) {
    showBanner("That page is for administrators.", "warning");
    ctx.go("#/participants");
    return;
  }
  (r.keys || []).forEach((k, i) => params.set(k, m[i + 1]));
  if (cleanup) {
    try { cleanup(); } catch (err) { console.error(err); }
    cleanup = null;
  }
  const main = document.getElementById("main");
  main.replaceChildren();
  for (const link of document.querySelectorAll("#main-nav a")) {
    if (link.getAttribute("href") === `#${path}`) link.setAttribute("aria-current", "page");
    else link.removeAttribute("aria-current");
  }
  const screen = await import(r.module);
  const result = await screen.render(main, params, ctx);
  if (typeof result === "function") cleanup = result;
  // Screen readers and the keyboard start at the new screen, unless the screen focused a field itself.
  if (!main.contains(document.activeElement) || document.activeElement === document.body) {
    main.focus({ preventScroll: true });
  }
}

window.addEventListener("fesdash:unauthorized", () => {
  if (!ctx.user) return;
  const { path } = currentPath();
  ctx.loggedOut("Your log-in has expired. Log in again; the station carries on meanwhile, and the " +
    "emergency stop still works.");
  if (path !== "/login") ctx.go(`#/login?next=${encodeURIComponent(path)}`);
});

async function logout() {
  try {
    await api.post("/auth/logout", {}, { quiet401: true });
  } catch {
    // Already logged out on the server; the page forgets the user either way.
  }
  ctx.loggedOut("");
  showBanner("You have logged out.", "info");
  ctx.go("#/login");
}

async function main() {
  startStation();
  document.getElementById("logout").addEventListener("click", logout);
  await ctx.refreshUser();
  window.addEventListener("hashchange", route);
  route();
}

main();
