// DOM helpers. Every string becomes a text node or an attribute value: nothing user-supplied is
// ever parsed as HTML (no innerHTML anywhere in the frontend). null, undefined and false
// children are skipped (the DOM's own append would write them as the text "null").
import { fmtInstant } from "./time.js";

export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (k === "class") el.className = v;
    else if (k === "dataset") Object.assign(el.dataset, v);
    else if (k === "value") el.value = v;
    else if (k === "checked" || k === "disabled" || k === "selected" || k === "hidden") el[k] = !!v;
    else el.setAttribute(k, v === true ? "" : String(v));
  }
  append(el, children);
  return el;
}

export function append(el, children) {
  for (const c of children.flat(Infinity)) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

// append children to el, skipping null/undefined/false (use instead of el.append)
export function put(el, ...children) { return append(el, children); }

export function clear(el) { while (el.firstChild) el.removeChild(el.firstChild); return el; }

export function fmtNum(v, digits = 4) {
  if (v === null || v === undefined || v === "") return "–";
  if (typeof v !== "number") return String(v);
  if (Number.isInteger(v)) return String(v);
  return Number(v.toPrecision(digits)).toString();
}

// a time in the chosen time zone (time.js) with its UTC offset, e.g. 2026-12-13 07:23:52 +01:00
export function fmtTime(iso) {
  if (!iso) return "–";
  const ms = Date.parse(iso);
  if (Number.isNaN(ms)) return String(iso);
  return fmtInstant(ms);
}

// a Unix time in seconds (e.g. loop timing's t0_unix_s), as a time
export function fmtUnix(s) {
  return typeof s === "number" && Number.isFinite(s) ? fmtInstant(s * 1000) : "–";
}

export function fmtDuration(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return "–";
  s = Math.max(0, s);
  const m = Math.floor(s / 60);
  return m ? `${m} min ${(s - 60 * m).toFixed(0)} s` : `${s.toFixed(1)} s`;
}

export function badge(text, kind) { return h("span", { class: `badge ${kind || text || ""}` }, text || "–"); }

export function link(href, ...children) { return h("a", { href }, ...children); }

export function table(headers, rows, attrs = {}) {
  // a wrapper that may scroll sideways is reachable by the keyboard (axe:
  // scrollable-region-focusable), named by the table's label or its first columns
  const name = attrs["aria-label"] || `table of ${headers.filter((x) => !(x instanceof Node)).slice(0, 3).join(", ")}`;
  return h("div", { class: "table-wrap", tabindex: "0", role: "region", "aria-label": name }, h("table", attrs,
    h("thead", {}, h("tr", {}, headers.map((x) => (x instanceof Node ? x : h("th", {}, x))))),
    h("tbody", {}, rows)));
}

export function dl(pairs) {
  return h("dl", { class: "kv" }, pairs.map(([k, v]) => [h("dt", {}, k), h("dd", {}, v)]));
}
