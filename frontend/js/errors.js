// Errors people can act on: the API's validation details ({loc, msg, type, ctx}) in words
// (field names, 1-based item and line numbers instead of API paths and zero-based indices,
// "did you mean" for a misspelt name), and the worker's abort reasons in plain words with
// what to do next (the technical reason is always kept beside them).

// --- names the forms know ------------------------------------------------------------------

export const CRITERIA = ["torque_rms_error_pct", "torque_peak_error_pct", "stroke_time_s", "final_position_error_deg",
  "overshoot_deg", "peak_pressure_bar", "metrics"];
const CRITERION_FIELDS = { stroke_time_s: ["min", "max", "marginal_below", "marginal_above"],
  metrics: ["min", "max", "nominal", "tolerance", "marginal"] };
const UPPER_LIMIT_FIELDS = ["max", "marginal_above"];
export const STEP_FIELDS = {
  hold: ["type", "duration_s"], ramp: ["type", "target_deg", "speed_deg_s"],
  stroke: ["type", "speed_deg_s", "start_hold_s", "open_hold_s"], cycles: ["type", "count", "dwell_s", "steps"],
  step: ["type", "target_deg", "settle_s", "reversal_s"],
  step_series: ["type", "positions_deg", "step_sizes_pct", "directions", "settle_s", "approach_speed_deg_s", "reversal_s"],
  ramp_loop: ["type", "from_deg", "to_deg", "speed_deg_s", "hold_s"],
  prompt: ["type", "message", "timeout_s"],
};

export function editDistance(a, b) {
  const d = Array.from({ length: b.length + 1 }, (_, j) => j);
  for (let i = 1; i <= a.length; i++) {
    let prev = d[0]; d[0] = i;
    for (let j = 1; j <= b.length; j++) {
      const cur = d[j];
      d[j] = Math.min(d[j] + 1, d[j - 1] + 1, prev + (a[i - 1] === b[j - 1] ? 0 : 1));
      prev = cur;
    }
  }
  return d[b.length];
}

// the closest of candidates to name, if close enough to be a likely misspelling
export function closest(name, candidates) {
  let best = null; let bestD = Infinity;
  for (const c of candidates) {
    const dist = editDistance(String(name).toLowerCase(), c.toLowerCase());
    if (dist < bestD) { best = c; bestD = dist; }
  }
  return best !== null && bestD <= Math.max(2, Math.ceil(String(name).length / 3)) ? best : null;
}

function namesFor(path) {
  // path: the loc below the field, e.g. ["criteria", "torque_rms_error_pct"] or ["sequence", 0, "ramp"]
  const [field, ...rest] = path;
  if (field === "criteria") {
    if (rest.length === 0) return CRITERIA;
    if (rest[0] === "metrics") return rest.length === 2 ? CRITERION_FIELDS.metrics : null;
    if (rest.length === 1) return CRITERION_FIELDS[rest[0]] || UPPER_LIMIT_FIELDS;
  }
  if (field === "sequence" || rest.includes("steps")) {
    const type = [...path].reverse().find((x) => typeof x === "string" && STEP_FIELDS[x]);
    return type ? STEP_FIELDS[type] : null;
  }
  return null;
}

// --- a validation message in words ------------------------------------------------------------

function choicesIn(msg) {
  const m = /(?:choose one of|expected tags:|one of)\s+(.+)$/i.exec(msg || "");
  return m ? m[1].split(/,\s*|\s+or\s+/).map((x) => x.replace(/['"\s.]/g, "")).filter(Boolean) : [];
}

// one detail's message, in words (no "Input should be", no "Value error,")
export function wordsOf(d) {
  const msg = String(d.msg || "").replace(/^Value error, /, "");
  const ctx = d.ctx || {};
  const loc = Array.isArray(d.loc) ? d.loc : [];
  const name = loc[loc.length - 1];
  switch (d.type) {
    case "extra_forbidden": {
      const names = namesFor(loc.slice(1, -1));
      const best = names ? closest(String(name), names) : null;
      const kind = loc[1] === "criteria" && loc.length === 3 ? "criterion" : "name";
      return `unknown ${kind} '${name}'${best ? `: did you mean '${best}'?` : ""}` +
        (names ? ` (valid: ${names.filter((n) => n !== "type").join(", ")})` : "");
    }
    case "missing": return "is required";
    case "less_than_equal": return `must be at most ${ctx.le}`;
    case "less_than": return `must be below ${ctx.lt}`;
    case "greater_than_equal": return `must be at least ${ctx.ge}`;
    case "greater_than": return `must be greater than ${ctx.gt}`;
    case "too_short": return ctx.min_length === 1 ? "must not be empty" : `needs at least ${ctx.min_length} items`;
    case "too_long": return `may have at most ${ctx.max_length} items`;
    case "string_too_short": return ctx.min_length === 1 ? "must not be empty" : `needs at least ${ctx.min_length} characters`;
    case "string_too_long": return `may have at most ${ctx.max_length} characters`;
    case "union_tag_invalid": {
      const tags = String(ctx.expected_tags || "").split(",").map((x) => x.replace(/['\s]/g, "")).filter(Boolean);
      const best = closest(String(ctx.tag), tags);
      return `unknown step type '${ctx.tag}'${best ? `: did you mean '${best}'?` : ""} (valid: ${tags.join(", ")})`;
    }
    default: break;
  }
  const unknown = /^unknown (\w+) '([^']+)'/.exec(msg);
  if (unknown) {
    const best = closest(unknown[2], choicesIn(msg));
    if (best) return `${msg.split(";")[0]}: did you mean '${best}'? (${msg.split(";").slice(1).join(";").trim()})`;
  }
  return msg.replace(/^Input should be /, "should be ");
}

// where inside a field a detail points (loc below the field), in words: "step 2 (ramp),
// target_deg"; zero-based list indices become 1-based numbers
export function whereIn(rest) {
  const out = [];
  for (let i = 0; i < rest.length; i++) {
    const x = rest[i];
    if (typeof x === "number") {
      const type = typeof rest[i + 1] === "string" && STEP_FIELDS[rest[i + 1]] ? rest[++i] : null;
      out.push(type ? `step ${x + 1} (${type})` : `item ${x + 1}`);
    } else if (x !== "steps") out.push(String(x));
  }
  return out.join(", ");
}

// --- abort reasons ---------------------------------------------------------------------------

const ABORTS = [
  ["stale measurements", "The rig's measurements stopped arriving in time.",
    "Check the CAN connection and the rig's I/O node, then start the run again."],
  ["rig lost", "The rig stopped answering: no measurement arrived.",
    "Check that the rig's I/O node is powered and connected (CAN), then start the run again."],
  ["worker lost", "The control program driving the rig stopped reporting (its lease ran out).",
    "Check that the rig's worker is running (valverig worker); the rig was left in its safe state."],
  ["worker stopped before the run ended", "The control program was stopped while the run ran.",
    "Start the run again when the worker is back."],
  ["worker error", "The control program failed.", "Start the run again; if it repeats, give the technical reason to the administrator."],
  ["cancelled by the operator", "The run was cancelled by an operator.", "Nothing to fix: start it again when you want."],
  ["cancelled before it started", "The run was cancelled while it waited for the rig.", "Nothing to fix: start it again when you want."],
  ["bus fault", "The CAN bus reported a fault.", "Check the bus wiring, termination and the rig's I/O node, then start again."],
  ["emergency stop pressed", "The emergency stop was pressed.", "Find out why, make the rig safe, release the e-stop, then start again."],
  ["guard door open", "The guard door was opened.", "Close the guard door, then start the run again."],
  ["rig i/o watchdog tripped", "The rig's own watchdog stopped the hydraulics: it heard nothing from the control program in time.",
    "Check the CAN connection and the worker's machine load, then start again."],
  ["over-pressure", "The pressure went above its limit.", "Check the rig's pressure limit, the profile and the controller settings before running again."],
  ["over-torque", "The torque went above the device's or the rig's limit.", "Check the device's maximum allowable torque and the profile before running again."],
  ["tracking error", "The torque did not follow its reference closely enough.", "Check the controller settings and the device; the stability check on the job page may help."],
  ["angle outside", "The valve moved outside its run.", "Check the angle encoder's mounting and calibration, and the device's end stops."],
  ["pre-charge failed", "The hydraulics could not be pressurised before the run.", "Check the pump, the accumulator pre-charge and the supply pressure."],
  ["trace not stored", "The measurements could not be stored in the database.", "Check the database (disk space, connection), then start again."],
  ["snapshot not runnable", "What the run was queued with cannot be run.", "Edit the job or the rig as the technical reason says, then queue a new run."],
  ["rig node restarted", "The rig's I/O node restarted during the run.", "Check the node's power supply, then start again."],
  ["operator prompt not confirmed", "Nobody confirmed the operator prompt in time: the run was stopped, the rig made safe.",
    "Queue the run again and confirm the prompt on the run page when it asks (or give the prompt a longer timeout_s in the job)."],
];

// {plain, next, technical} of an abort reason; unknown reasons are shown as they are
export function abortReason(reason) {
  const r = String(reason || "").trim();
  const low = r.toLowerCase();
  for (const [prefix, plain, next] of ABORTS) if (low.startsWith(prefix)) return { plain, next, technical: r };
  return { plain: r, next: null, technical: r };
}
