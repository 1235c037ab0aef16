// Shared page furniture: the error banner, inline field errors (every error of a refusal at
// once, each next to its field, in words), the confirmation dialog, the loading indicator,
// role checks.
import { h, clear } from "./dom.js";
import { wordsOf, whereIn } from "./errors.js";

const RANK = { viewer: 0, technician: 1, admin: 2 };

export const session = { user: null };

export function can(role) {
  const u = session.user;
  return !!u && RANK[u.role] >= RANK[role];
}

export function banner(message, kind = "error") {
  const el = document.getElementById("banner");
  if (!message) { el.hidden = true; clear(el); return; }
  el.className = kind === "info" ? "info" : "";
  clear(el).append(message);
  el.hidden = false;
}

export function errorBox(err) {
  return h("p", { class: "error", role: "alert" }, err && err.message ? err.message : String(err));
}

// The details of a refusal by field: {field: [message, ...]} (deduplicated) and the rest.
// locate(field, rest, detail) may say where inside the field a detail points ("line 3"); the
// default names list items 1-based ("step 2 (ramp), target_deg").
export function detailsByField(err, locate) {
  const byField = {}; const other = [];
  for (const d of err.detail || []) {
    const loc = Array.isArray(d.loc) ? d.loc : [];
    const [where, field, ...rest] = loc;
    const text = wordsOf(d);
    if ((where !== "body" && where !== "query") || typeof field !== "string") { other.push(text); continue; }
    const at = (locate && locate(field, rest, d)) ?? whereIn(namedIn(rest, d));
    const msg = at ? `${at}: ${text}` : text;
    const list = (byField[field] ||= []);
    if (!list.includes(msg)) list.push(msg);
  }
  return { byField, other: [...new Set(other)] };
}

// the part of a detail's path that says where: an unknown name is said by the message itself
export function namedIn(rest, d) { return d && d.type === "extra_forbidden" ? rest.slice(0, -1) : rest; }

// Show a refusal's messages next to the fields (inputs carry name=field), every one at once;
// what belongs to no field goes to the banner. extra: {field: [message]} found by the page
// itself (a JSON field that does not parse, a serial already taken).
export function showFieldErrors(form, err, { locate, extra = {} } = {}) {
  clearMarks(form);
  const { byField, other } = err ? detailsByField(err, locate) : { byField: {}, other: [] };
  for (const [f, msgs] of Object.entries(extra)) for (const m of msgs) if (!(byField[f] ||= []).includes(m)) byField[f].push(m);
  const unplaced = [...other];
  let shown = 0;
  for (const [field, msgs] of Object.entries(byField)) {
    const input = form.querySelector(`[name="${CSS.escape(field)}"]`);
    if (!input) { unplaced.push(...msgs.map((m) => `${field}: ${m}`)); continue; }
    const id = `${input.id || field}-error`;
    input.classList.add("invalid");
    input.setAttribute("aria-invalid", "true");
    input.setAttribute("aria-describedby", id);
    input.insertAdjacentElement("afterend", h("div", { class: "field-error", id, "data-field": field },
      msgs.length > 1 ? h("ul", {}, msgs.map((m) => h("li", {}, m))) : msgs[0]));
    shown++;
  }
  const first = form.querySelector(".invalid");
  if (first) first.focus();
  if (!shown && !unplaced.length) { banner(err ? err.message : null); return; }
  banner(shown
    ? `Please correct ${shown === 1 ? "the field" : `the ${shown} fields`} marked below.${unplaced.length ? ` Also: ${unplaced.join("; ")}` : ""}`
    : `Please correct the input: ${unplaced.join("; ")}`);
}

function clearMarks(form) {
  for (const el of form.querySelectorAll(".field-error")) el.remove();
  for (const el of form.querySelectorAll(".invalid")) {
    el.classList.remove("invalid"); el.removeAttribute("aria-invalid"); el.removeAttribute("aria-describedby");
  }
}

export function clearFieldErrors(form) {
  clearMarks(form);
  banner(null);
}

export function field(label, input, hint) {
  return h("div", { class: input.dataset.wide ? "wide" : "" },
    h("label", { for: input.id }, label, hint ? h("span", { class: "hint" }, ` (${hint})`) : null), input);
}

let uid = 0;
export function input(name, value, attrs = {}) {
  return h("input", { id: `f-${name}-${++uid}`, name, value: value ?? "", ...attrs });
}

export function textarea(name, value, attrs = {}) {
  const el = h("textarea", { id: `f-${name}-${++uid}`, name, dataset: { wide: "1" }, ...attrs });
  el.value = value ?? "";
  return el;
}

export function select(name, options, value, attrs = {}) {
  return h("select", { id: `f-${name}-${++uid}`, name, ...attrs },
    options.map(([v, label]) => h("option", { value: v, selected: String(v) === String(value) }, label)));
}

// JSON of the named textareas: {values, errors}; a text that does not parse is an error of
// its field (with the line and column), so that every field's problem is shown at once
export function parseJsonFields(form, names, { optional = [] } = {}) {
  const values = {}; const errors = {};
  for (const name of names) {
    const text = form.querySelector(`[name="${name}"]`).value.trim();
    if (!text && optional.includes(name)) { values[name] = null; continue; }
    try { values[name] = JSON.parse(text); } catch (e) { errors[name] = [`not valid JSON: ${jsonWhere(text, e)}`]; }
  }
  return { values, errors };
}

function jsonWhere(text, e) {
  const at = jsonErrorAt(text);
  const msg = String(e.message || "").replace(/^JSON\.parse: /, "").replace(/ in JSON at position \d+.*$/, "");
  if (at === null) return msg;
  const upto = text.slice(0, at);
  const line = upto.split("\n").length; const col = at - upto.lastIndexOf("\n");
  return `${msg} (line ${line}, column ${col})`;
}

// the offset of the first JSON syntax error in text (null if it parses): browsers' messages
// do not all say where
export function jsonErrorAt(text) {
  let i = 0;
  const fail = () => { throw i; };
  const ws = () => { while (i < text.length && " \t\n\r".includes(text[i])) i++; };
  const lit = (w) => { if (text.startsWith(w, i)) i += w.length; else fail(); };
  const str = () => {
    i++;
    while (i < text.length && text[i] !== '"') {
      if (text[i] === "\\") i++;
      else if (text.charCodeAt(i) < 0x20) fail();
      i++;
    }
    if (text[i] !== '"') fail();
    i++;
  };
  const num = () => { const m = /^-?(0|[1-9]\d*)(\.\d+)?([eE][+-]?\d+)?/.exec(text.slice(i)); if (!m) fail(); i += m[0].length; };
  const value = () => {
    ws();
    const c = text[i];
    if (c === "{") {
      i++; ws();
      if (text[i] === "}") { i++; return; }
      for (;;) { ws(); if (text[i] !== '"') fail(); str(); ws(); if (text[i] !== ":") fail(); i++; value(); ws();
        if (text[i] === ",") { i++; continue; } if (text[i] === "}") { i++; return; } fail(); }
    }
    if (c === "[") {
      i++; ws();
      if (text[i] === "]") { i++; return; }
      for (;;) { value(); ws(); if (text[i] === ",") { i++; continue; } if (text[i] === "]") { i++; return; } fail(); }
    }
    if (c === '"') return str();
    if (c === "t") return lit("true");
    if (c === "f") return lit("false");
    if (c === "n") return lit("null");
    return num();
  };
  try { value(); ws(); if (i < text.length) fail(); return null; } catch (at) { return typeof at === "number" ? Math.min(at, text.length) : null; }
}

// JSON from a textarea; a parse error is shown inline and thrown
export function parseJsonField(form, name, { optional = false } = {}) {
  const { values, errors } = parseJsonFields(form, [name], { optional: optional ? [name] : [] });
  if (errors[name]) {
    showFieldErrors(form, null, { extra: errors });
    throw new Error("Some fields need correcting (see the messages next to them).");
  }
  return values[name];
}

// --- the confirmation dialog ---------------------------------------------------------------

// A modal dialog (the browser's <dialog>: focus kept inside, Escape cancels); resolves true
// when confirmed. body: nodes or text.
export function confirmDialog({ title, body = [], confirm = "Confirm", cancel = "Back", danger = false }) {
  return new Promise((resolve) => {
    const ok = h("button", { type: "button", id: "confirm-ok", class: danger ? "danger" : "" }, confirm);
    const no = h("button", { type: "button", id: "confirm-cancel", class: "secondary" }, cancel);
    const dlg = h("dialog", { id: "confirm-dialog", "aria-labelledby": "confirm-title" },
      h("h2", { id: "confirm-title" }, title), h("div", { class: "dialog-body" }, body),
      h("div", { class: "actions" }, ok, no));
    let done = false;
    const finish = (v) => { if (done) return; done = true; if (dlg.open) dlg.close(); dlg.remove(); resolve(v); };
    ok.addEventListener("click", () => finish(true));
    no.addEventListener("click", () => finish(false));
    dlg.addEventListener("cancel", (e) => { e.preventDefault(); finish(false); });
    document.body.append(dlg);
    dlg.showModal();
    no.focus();
  });
}

// --- loading --------------------------------------------------------------------------------

// a placeholder that appears only if the wait exceeds 300 ms (no flicker for fast answers)
export function loading(text = "Loading…", { delayMs = 300, id } = {}) {
  const el = h("p", { class: "loading muted", role: "status", id, hidden: true }, h("span", { class: "spinner", "aria-hidden": "true" }), ` ${text}`);
  const t = setTimeout(() => { el.hidden = false; }, delayMs);
  el.stop = () => { clearTimeout(t); el.remove(); };
  return el;
}
