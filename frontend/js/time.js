// Times on screen: the API speaks UTC (ISO 8601 with an offset); the browser shows them in a
// time zone of the user's choice (default: the browser's own), always with the offset, so a
// time read off the screen is never ambiguous. The choice is a display preference kept in
// localStorage (no credential is ever stored there).

const KEY = "valverig.timeZone";
const formatters = new Map();

export function browserZone() {
  try { return Intl.DateTimeFormat().resolvedOptions().timeZone || "UTC"; } catch { return "UTC"; }
}

export function validZone(zone) {
  if (typeof zone !== "string" || !zone) return false;
  try { new Intl.DateTimeFormat("en-US", { timeZone: zone }); return true; } catch { return false; }
}

// the zone times are shown in: the chosen one, else the browser's
export function timeZone() {
  let z = null;
  try { z = localStorage.getItem(KEY); } catch { /* storage unavailable: the browser's zone */ }
  return validZone(z) ? z : browserZone();
}

export function setTimeZone(zone) {
  try {
    if (!zone || zone === browserZone()) localStorage.removeItem(KEY); else localStorage.setItem(KEY, zone);
  } catch { /* not kept: this page only */ }
}

export function zoneChoices() {
  const all = typeof Intl.supportedValuesOf === "function" ? Intl.supportedValuesOf("timeZone") : [];
  return [...new Set([browserZone(), "UTC", ...all])];
}

function formatter(zone) {
  let f = formatters.get(zone);
  if (!f) {
    f = new Intl.DateTimeFormat("en-US", { timeZone: zone, hourCycle: "h23", year: "numeric", month: "2-digit",
      day: "2-digit", hour: "2-digit", minute: "2-digit", second: "2-digit" });
    formatters.set(zone, f);
  }
  return f;
}

// wall-clock fields of the instant ms (Unix milliseconds) in zone
export function wallClock(ms, zone = timeZone()) {
  const p = {};
  for (const { type, value } of formatter(zone).formatToParts(new Date(ms))) p[type] = value;
  return { year: Number(p.year), month: Number(p.month), day: Number(p.day),
    hour: Number(p.hour) % 24, minute: Number(p.minute), second: Number(p.second) };
}

// the zone's offset from UTC at the instant ms, in minutes (east positive)
export function offsetMinutes(ms, zone = timeZone()) {
  const w = wallClock(ms, zone);
  const asUtc = Date.UTC(w.year, w.month - 1, w.day, w.hour, w.minute, w.second);
  return Math.round((asUtc - (Math.floor(ms / 1000) * 1000)) / 60000);
}

const pad = (n, k = 2) => String(Math.trunc(Math.abs(n))).padStart(k, "0");

export function fmtOffset(min) {
  return `${min >= 0 ? "+" : "-"}${pad(Math.floor(Math.abs(min) / 60))}:${pad(Math.abs(min) % 60)}`;
}

// 2026-12-13 07:23:52 +01:00 (seconds: false drops them)
export function fmtInstant(ms, { zone = timeZone(), seconds = true } = {}) {
  if (!Number.isFinite(ms)) return "–";
  const w = wallClock(ms, zone);
  return `${w.year}-${pad(w.month)}-${pad(w.day)} ${pad(w.hour)}:${pad(w.minute)}${seconds ? `:${pad(w.second)}` : ""} ` +
    fmtOffset(offsetMinutes(ms, zone));
}

export function fmtDate(ms, zone = timeZone()) {
  const w = wallClock(ms, zone);
  return `${w.year}-${pad(w.month)}-${pad(w.day)}`;
}

// "YYYY-MM-DDTHH:MM" of a datetime-local input, read as a wall-clock time of zone -> ISO (UTC)
export function wallToIso(local, zone = timeZone()) {
  const m = /^(\d{4})-(\d{2})-(\d{2})T(\d{2}):(\d{2})(?::(\d{2}))?$/.exec(local || "");
  if (!m) return "";
  const guess = Date.UTC(+m[1], +m[2] - 1, +m[3], +m[4], +m[5], +(m[6] || 0));
  // the offset at the instant depends on the instant: two rounds settle it (DST changes)
  let t = guess - offsetMinutes(guess, zone) * 60000;
  t = guess - offsetMinutes(t, zone) * 60000;
  return new Date(t).toISOString();
}

// ISO -> "YYYY-MM-DDTHH:MM" in zone, for a datetime-local input
export function isoToWall(iso, zone = timeZone()) {
  const ms = Date.parse(iso || "");
  if (Number.isNaN(ms)) return "";
  const w = wallClock(ms, zone);
  return `${w.year}-${pad(w.month)}-${pad(w.day)}T${pad(w.hour)}:${pad(w.minute)}`;
}
