// Shared page furniture: the error banner, inline field errors, role checks.
import { h, clear } from "./dom.js";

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

// Show a 422's messages next to the fields (inputs carry name=field); the rest in the banner.
export function showFieldErrors(form, err) {
  for (const el of form.querySelectorAll(".field-error")) el.remove();
  for (const el of form.querySelectorAll(".invalid")) el.classList.remove("invalid");
  const byField = err.fieldErrors ? err.fieldErrors() : {};
  let shown = 0;
  for (const [field, msgs] of Object.entries(byField)) {
    const input = form.querySelector(`[name="${CSS.escape(field)}"]`);
    if (!input) continue;
    input.classList.add("invalid");
    input.insertAdjacentElement("afterend", h("div", { class: "field-error", "data-field": field }, msgs.join("\n")));
    shown++;
  }
  const first = form.querySelector(".invalid");
  if (first) first.focus();
  banner(shown ? "Some fields need correcting (see the messages next to them)." : err.message);
}

export function clearFieldErrors(form) {
  for (const el of form.querySelectorAll(".field-error")) el.remove();
  for (const el of form.querySelectorAll(".invalid")) el.classList.remove("invalid");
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

// JSON from a textarea; a parse error is shown inline and thrown
export function parseJsonField(form, name, { optional = false } = {}) {
  const el = form.querySelector(`[name="${name}"]`);
  const text = el.value.trim();
  if (!text && optional) return null;
  try {
    return JSON.parse(text);
  } catch (e) {
    el.classList.add("invalid");
    el.insertAdjacentElement("afterend", h("div", { class: "field-error" }, `not valid JSON: ${e.message}`));
    throw new Error("Some fields need correcting (see the messages next to them).");
  }
}
