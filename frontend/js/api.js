// The API client: the session cookie (sent by the browser, HttpOnly) and the CSRF token echoed
// from the readable valverig_csrf cookie on every write. No token is kept in JavaScript storage.

export const API = "/api/v1";

export class ApiError extends Error {
  constructor(status, detail, message) {
    super(message);
    this.status = status;
    this.detail = Array.isArray(detail) ? detail : [];
  }

  // {field: [messages]} from a 422's detail (loc ["body", field, ...rest])
  fieldErrors() {
    const out = {};
    for (const d of this.detail) {
      const loc = Array.isArray(d.loc) ? d.loc : [];
      const [where, field, ...rest] = loc;
      if (where !== "body" || field === undefined) continue;
      const path = rest.length ? `${rest.join(".")}: ` : "";
      (out[field] ||= []).push(path + d.msg);
    }
    return out;
  }
}

function csrfToken() {
  const m = document.cookie.match(/(?:^|;\s*)valverig_csrf=([^;]*)/);
  return m ? decodeURIComponent(m[1]) : "";
}

function messages(detail) {
  if (typeof detail === "string") return detail;
  return (detail || []).map((d) => d.msg).filter(Boolean).join("; ");
}

export function plainMessage(status, detail) {
  const m = messages(detail);
  switch (status) {
    case 0: return "The server cannot be reached. Check the connection and try again.";
    case 401: return "You are not signed in, or your session has ended. Please sign in again.";
    case 403: return `You are not allowed to do this${m ? `: ${m}` : "."}`;
    case 404: return `Not found${m ? `: ${m}` : "."}`;
    case 409: return `This conflicts with the stored data: ${m || "reload and try again."}`;
    case 413: return `That is too large: ${m || "send less data."}`;
    case 422: return `Please correct the input: ${m}`;
    case 429: return `Too many attempts: ${m || "wait a moment and try again."}`;
    default:
      if (status >= 500) return `The server had a problem (error ${status}). Try again; if it persists, tell the administrator.`;
      return m || `The request failed (error ${status}).`;
  }
}

// the page-wide loading indicator (#busy): shown while a request has been waiting for more
// than BUSY_MS; background requests (polling) never show it
const BUSY_MS = 300;
let pending = 0;
let busyTimer = null;
function busy(delta) {
  pending += delta;
  const el = document.getElementById("busy");
  if (!el) return;
  if (pending > 0 && !busyTimer && el.hidden) busyTimer = setTimeout(() => { busyTimer = null; if (pending > 0) el.hidden = false; }, BUSY_MS);
  if (pending <= 0) { pending = 0; clearTimeout(busyTimer); busyTimer = null; el.hidden = true; }
}

let unauthorizedHandler = null;
export function onUnauthorized(fn) { unauthorizedHandler = fn; }

export async function api(path, opts = {}) {
  if (opts.background) return request(path, opts);
  busy(1);
  try { return await request(path, opts); } finally { busy(-1); }
}

async function request(path, { method = "GET", body, headers = {}, raw = false, signal, quiet401 = false } = {}) {
  const h = { Accept: "application/json", ...headers };
  let payload = body;
  if (body !== undefined && typeof body !== "string" && !(body instanceof FormData) && !(body instanceof Blob)) {
    h["Content-Type"] = "application/json";
    payload = JSON.stringify(body);
  }
  if (method !== "GET" && method !== "HEAD") h["X-CSRF-Token"] = csrfToken();
  let r;
  try {
    r = await fetch(API + path, { method, body: payload, headers: h, credentials: "same-origin", signal });
  } catch (err) {
    if (err && err.name === "AbortError") throw err;
    throw new ApiError(0, [], plainMessage(0));
  }
  if (!r.ok) {
    let detail = [];
    try { detail = (await r.json()).detail; } catch { /* not JSON */ }
    const err = new ApiError(r.status, detail, plainMessage(r.status, detail));
    if (r.status === 401 && !quiet401 && unauthorizedHandler) unauthorizedHandler(err);
    throw err;
  }
  if (raw) return r;
  if (r.status === 204) return null;
  return r.json();
}

export function qs(params) {
  const u = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) if (v !== undefined && v !== null && v !== "") u.set(k, v);
  const s = u.toString();
  return s ? `?${s}` : "";
}

// every item of a paged list (limit 500 per page)
export async function all(path, params = {}, opts = {}) {
  const out = [];
  for (let offset = 0; ; offset += 500) {
    const page = await api(path + qs({ ...params, limit: 500, offset }), opts);
    out.push(...page.items);
    if (out.length >= page.total || !page.items.length) return out;
  }
}
