// Small DOM helpers shared by the screens: element building without innerHTML (no injection from data).

export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") el.className = value;
    else if (key === "dataset") Object.assign(el.dataset, value);
    else if (key.startsWith("on") && typeof value === "function") el.addEventListener(key.slice(2), value);
    else if (value === true) el.setAttribute(key, "");
    else el.setAttribute(key, String(value));
  }
  append(el, children);
  return el;
}

function append(el, children) {
  for (const child of children.flat(Infinity)) {
    if (child === undefined || child === null || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
}

export function clear(el, ...children) {
  el.replaceChildren();
  append(el, children);
  return el;
}

export function fmt(value, digits = 2, unit = "") {
  if (value === undefined || value === null || Number.isNaN(value)) return "–";
  if (typeof value !== "number") return String(value);
  const s = value.toFixed(digits);
  return unit ? `${s} ${unit}` : s;
}

export function fmtTime(iso) {
  if (!iso) return "–";
  const d = new Date(iso);
  return Number.isNaN(d.getTime()) ? String(iso) : d.toLocaleString();
}

// A status line under a form or step: role=status for polite announcements, role=alert for errors.
export function message(el, text, kind = "info") {
  el.textContent = text || "";
  el.className = `msg msg-${kind}`;
  el.setAttribute("role", kind === "error" ? "alert" : "status");
}

// Run an async action from a button, disabling it meanwhile and showing errors next to it.
export async function withButton(button, msgEl, action) {
  const was = button.disabled;
  button.disabled = true;
  button.setAttribute("aria-busy", "true");
  try {
    if (msgEl) message(msgEl, "");
    return await action();
  } catch (err) {
    if (msgEl) message(msgEl, err.detail || err.message, "error");
    else throw err;
    return undefined;
  } finally {
    button.removeAttribute("aria-busy");
    button.disabled = was;
  }
}

export function field(label, input, help) {
  const id = input.id || `f-${Math.random().toString(36).slice(2, 9)}`;
  input.id = id;
  const helpId = help ? `${id}-help` : undefined;
  if (helpId) input.setAttribute("aria-describedby", helpId);
  return h("div", { class: "field" },
    h("label", { for: id }, label), input, help ? h("small", { id: helpId, class: "help" }, help) : null);
}

export function table(columns, rows, { caption, empty = "Nothing yet." } = {}) {
  const head = h("tr", {}, columns.map((c) => h("th", { scope: "col" }, c.label)));
  const body = rows.length
    ? rows.map((r) => h("tr", {}, columns.map((c) => h("td", {}, c.render ? c.render(r) : fmt(r[c.key])))))
    : [h("tr", {}, h("td", { colspan: columns.length, class: "empty" }, empty))];
  return h("table", { class: "data" }, caption ? h("caption", {}, caption) : null,
    h("thead", {}, head), h("tbody", {}, body));
}

export function downloadText(filename, text, type = "application/json") {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = h("a", { href: url, download: filename });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}

// Progress for anything that may take longer than a second: an indeterminate bar and the seconds so far,
// in `el`, until the returned function is called.
export function busy(el, text) {
  const started = performance.now();
  const label = h("span", {}, text);
  const bar = h("progress", { "aria-label": text });
  el.replaceChildren(h("span", { class: "busy", role: "status" }, bar, " ", label));
  el.className = "msg msg-info";
  const timer = setInterval(() => {
    label.textContent = `${text} ${Math.round((performance.now() - started) / 1000)} s`;
  }, 1000);
  return () => {
    clearInterval(timer);
    el.replaceChildren();
  };
}
