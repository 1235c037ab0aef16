// The rig's interlock state as its worker last reported it (RigStatus frames; the rig's
// io_status field): e-stop, guard door, relief valve, watchdog, faults, armed, mode. Shown
// live on the rig and run pages; a rig that never reported says so.
import { api } from "./api.js";
import { h, clear, fmtTime } from "./dom.js";

// [field, label, text when true, text when false, true is a problem]
const FLAGS = [
  ["estop", "E-stop", "PRESSED", "released", true],
  ["guard_door_open", "Guard door", "OPEN", "closed", true],
  ["relief_active", "Relief valve", "active (venting)", "closed", false],
  ["watchdog_tripped", "Rig watchdog", "TRIPPED", "ok", true],
  ["sensor_fault", "Sensors", "FAULT", "ok", true],
  ["over_pressure_fault", "Over-pressure", "FAULT", "ok", true],
  ["protocol_fault", "CAN protocol", "FAULT", "ok", true],
  ["armed", "Hydraulics", "armed", "not armed", false],
];
const MODES = { run: "run", safe: "safe state", depressurise: "depressurising" };
const STALE_MS = 5000;

// the panel's content for a rig's io_status (null or missing: never reported)
export function interlockContent(io) {
  if (!io || typeof io !== "object") return [h("p", { class: "muted", dataset: { role: "io-none" } }, "No status from the rig yet.")];
  const problems = FLAGS.filter(([k, , , , bad]) => bad && io[k] === true).map(([, label]) => label);
  const at = Date.parse(io.at || "");
  const stale = Number.isFinite(at) && Date.now() - at > STALE_MS;
  return [
    h("p", { class: problems.length ? "io-summary error" : "io-summary ok", dataset: { role: "io-summary" } },
      problems.length ? `Interlock: ${problems.join(", ")}` : "Interlocks clear",
      io.mode ? ` · mode: ${MODES[io.mode] || io.mode}` : ""),
    h("ul", { class: "io-flags" }, FLAGS.filter(([k]) => k in io).map(([k, label, yes, no, bad]) => {
      const v = io[k];
      const text = v === true ? yes : v === false ? no : "unknown";
      return h("li", { class: v === true && bad ? "io-bad" : "", dataset: { flag: k, value: String(v) } }, `${label}: `, h("strong", {}, text));
    })),
    h("p", { class: stale ? "muted io-stale error" : "muted", dataset: { role: "io-at" } },
      `reported ${fmtTime(io.at)}${stale ? " — no newer report: the rig's worker may be down" : ""}`),
  ];
}

export function interlockPanel(io, { id } = {}) {
  const el = h("section", { class: "interlocks", id, "aria-label": "Rig interlocks", "aria-live": "polite" },
    h("h3", {}, "Interlocks"), h("div", { class: "io-body" }, interlockContent(io)));
  el.update = (next) => { clear(el.querySelector(".io-body")).append(...interlockContent(next)); };
  return el;
}

// poll one rig's io_status every periodMs into a panel; returns the stop function
export function followRig(name, panel, { periodMs = 1000, onRig } = {}) {
  let stopped = false; let timer = null;
  const tick = async () => {
    try {
      const rig = await api(`/rigs/${encodeURIComponent(name)}`, { background: true });
      if (stopped) return;
      panel.update(rig.io_status);
      if (onRig) onRig(rig);
    } catch { /* shown by the next successful poll */ }
    if (!stopped) timer = setTimeout(tick, periodMs);
  };
  tick();
  return () => { stopped = true; clearTimeout(timer); };
}
