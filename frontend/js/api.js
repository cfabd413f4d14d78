// The one way the dashboard talks to the server's REST API (DESIGN.md section 5).
// Every state-changing request carries the CSRF token; a 401 means the log-in expired, which sends the
// user back to the log-in page while the station carries on (the e-stop does not go through here).

const CSRF_HEADER = "X-CSRF-Token";
const CSRF_COOKIE = "fesdash_csrf";
const CSRF_STORAGE = "fesdash.csrf";

export class ApiError extends Error {
  constructor(status, detail, body) {
    super(detail);
    this.status = status;
    this.detail = detail;
    this.body = body;
  }
}

function readCookie(name) {
  for (const part of document.cookie.split(";")) {
    const [k, ...v] = part.trim().split("=");
    if (k === name) return decodeURIComponent(v.join("="));
  }
  return null;
}

export function setCsrfToken(token) {
  if (token) sessionStorage.setItem(CSRF_STORAGE, token);
  else sessionStorage.removeItem(CSRF_STORAGE);
}

function csrfToken() {
  return readCookie(CSRF_COOKIE) || sessionStorage.getItem(CSRF_STORAGE);
}

// FastAPI's 422 bodies carry a list of {loc, msg}; turn them into one sentence that names the field.
export function describeDetail(detail) {
  if (detail == null) return "";
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) {
    return detail.map((d) => {
      const loc = (d.loc || []).filter((p) => p !== "body").join(".");
      return loc ? `${loc}: ${d.msg}` : d.msg;
    }).join("; ");
  }
  if (typeof detail === "object" && detail.message) return detail.message;
  return JSON.stringify(detail);
}

export async function request(method, path, body, { quiet401 = false } = {}) {
  const headers = { Accept: "application/json" };
  const init = { method, headers, credentials: "same-origin" };
  if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  if (method !== "GET") {
    const token = csrfToken();
    if (token) headers[CSRF_HEADER] = token;
  }
  let response;
  try {
    response = await fetch(`/api${path}`, init);
  } catch (err) {
    throw new ApiError(0, `The server cannot be reached (${err.message}).`, null);
  }
  const type = response.headers.get("content-type") || "";
  const data = type.includes("application/json") ? await response.json().catch(() => null)
    : await response.text();
  if (response.status === 401 && !quiet401) {
    window.dispatchEvent(new CustomEvent("fesdash:unauthorized"));
  }
  if (!response.ok) {
    const detail = data && typeof data === "object" ? describeDetail(data.detail) : String(data || "");
    throw new ApiError(response.status, detail || `${method} ${path} failed (${response.status})`, data);
  }
  return data;
}

export const api = {
  get: (path, opts) => request("GET", path, undefined, opts),
  post: (path, body = {}, opts) => request("POST", path, body, opts),
  patch: (path, body, opts) => request("PATCH", path, body, opts),
  put: (path, body, opts) => request("PUT", path, body, opts),
  del: (path, opts) => request("DELETE", path, undefined, opts),
};

// The emergency stop goes around everything above: no credentials, no CSRF token, no 401 handling, and
// keepalive so that it is sent even if the page is being closed (DESIGN.md section 3).
export async function postEstop(source = "dashboard") {
  const response = await fetch("/api/estop", {
    method: "POST",
    credentials: "omit",
    keepalive: true,
    headers: { "Content-Type": "application/json", Accept: "application/json" },
    body: JSON.stringify({ source }),
  });
  const data = await response.json().catch(() => null);
  if (!response.ok) throw new ApiError(response.status, describeDetail(data && data.detail), data);
  return data;
}

export function query(params) {
  const q = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) {
    if (v !== undefined && v !== null && v !== "") q.set(k, String(v));
  }
  const s = q.toString();
  return s ? `?${s}` : "";
}
