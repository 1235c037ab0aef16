// Test jobs: list, view (start a run on a chosen rig), create, edit with every field of the API.
import { api, all, qs } from "../api.js";
import { h, put, clear, fmtDuration, table, dl } from "../dom.js";
import { navigate } from "../router.js";
import { can, banner, field, input, textarea, select, showFieldErrors, clearFieldErrors, parseJsonFields, confirmDialog, loading, namedIn } from "../ui.js";
import { templateButtons, sequencePreview, checksCard } from "../quality.js";
import { whereIn } from "../errors.js";
import { startRunDialog } from "../start.js";

const STRATEGIES = [["pressure_limitation", "B: pressure limitation"], ["flow_control", "A: flow control"]];
const DEFAULT_SEQUENCE = [{ type: "stroke" }];
const DEFAULT_CRITERIA = { torque_rms_error_pct: { max: 5, marginal_above: 4 }, torque_peak_error_pct: { max: 15 }, stroke_time_s: { min: 8, max: 14 }, final_position_error_deg: { max: 1 } };

export async function jobsPage(ctx) {
  const retired = ctx.query.get("retired") === "1";
  const [jobs, profiles, devices, models] = await Promise.all([all("/jobs", { include_retired: retired }), all("/profiles", { include_retired: true }), all("/devices", { include_retired: true }), all("/device-models", { include_retired: true })]);
  if (!ctx.alive()) return;
  const pn = Object.fromEntries(profiles.map((p) => [p.id, `${p.name} v${p.version}`]));
  const serials = Object.fromEntries(devices.map((d) => [d.id, d.serial]));
  const mn = Object.fromEntries(models.map((m) => [m.id, m.model]));
  // a job tests a device model; the unit it pins, if any, in brackets
  const dn = (j) => `${mn[j.device_model_id] || `model ${j.device_model_id}`}${j.device_id != null ? ` (${serials[j.device_id] || j.device_id})` : ""}`;
  put(ctx.main, h("h1", {}, "Jobs"),
    h("div", { class: "actions" }, can("technician") ? h("a", { class: "button", href: "/jobs/new", id: "new-job" }, "New job") : null,
      h("a", { href: `/jobs${qs({ retired: retired ? "" : "1" })}` }, retired ? "hide retired" : "show retired")),
    table(["name", "profile", "device", "strategy", "duration", "criteria"], jobs.map((j) => h("tr", {},
      h("td", {}, h("a", { href: `/jobs/${j.id}` }, j.name), j.retired ? " (retired)" : ""), h("td", {}, pn[j.profile_id] || j.profile_id), h("td", {}, dn(j)),
      h("td", {}, j.strategy), h("td", {}, fmtDuration(j.sequence_duration_s)), h("td", {}, j.criteria_text.join("; ")))), { id: "jobs" }));
}

export async function jobPage(ctx) {
  const [job, rigs] = await Promise.all([api(`/jobs/${ctx.params[0]}`), all("/rigs")]);
  const [profile, device, model] = await Promise.all([api(`/profiles/${job.profile_id}`).catch(() => null),
    job.device_id != null ? api(`/devices/${job.device_id}`).catch(() => null) : null, api(`/device-models/${job.device_model_id}`).catch(() => null)]);
  if (!ctx.alive()) return;
  const modelText = model ? model.model : `device model ${job.device_model_id}`;
  const rigSel = select("rig", rigs.map((r) => [r.name, `${r.name} (${r.status})`]), rigs.find((r) => r.status === "idle")?.name, { id: "run-rig" });
  // the serial is asked in the start dialog (start.js), focused for a barcode scanner
  const start = h("button", { id: "start-run", onclick: startRun, "aria-haspopup": "dialog" }, "Start run…");
  const lotSerials = textarea("serials", "", { id: "lot-serials", rows: 5, spellcheck: "false", autocomplete: "off", placeholder: "one serial a line" });
  const lotCount = h("span", { class: "muted", id: "lot-count", role: "status" }, "no serial yet");
  lotSerials.addEventListener("input", () => {
    const k = lotSerials.value.split("\n").filter((l) => l.trim()).length;
    lotCount.textContent = k ? `${k} serial(s)` : "no serial yet";
  });
  const lotBtn = h("button", { type: "submit", id: "lot-start" }, "Queue the lot…");
  const lotForm = h("form", { class: "card", id: "lot-form", "aria-labelledby": "lot-title" },
    h("h2", { id: "lot-title" }, "Start a lot"),
    h("p", { class: "muted" }, "One run of this job for each serial, in this order, on the rig chosen above. Scan the units one after the other: the scanner's Enter starts the next line."),
    field("Serials (one a line)", lotSerials), lotCount,
    field("Name of the lot", input("name", "", { id: "lot-name", maxlength: 200, placeholder: `${job.name}: N units` }), "optional"),
    h("div", { class: "actions" }, lotBtn, h("a", { href: `/lots${qs({ job: job.id })}`, id: "job-lots" }, "Lots of this job")));
  lotForm.addEventListener("submit", startLot);
  const robust = h("button", { class: "secondary", id: "check-robustness", onclick: checkRobustness, title: "a robustness campaign (Tables IV and V) for this job's profile and device" }, "Check robustness first");
  const checksEl = h("div", { id: "checks-wrap" });
  const override = h("div", { class: "card", id: "override", hidden: true },
    h("p", { class: "error", id: "override-why" }),
    h("label", {}, h("input", { type: "checkbox", id: "override-check" }), " override the refusing check(s): run anyway"),
    h("input", { id: "override-reason", placeholder: "reason (audited)", style: "min-width:20em" }));
  let refused = [];
  let checking = 0;
  async function loadChecks() {
    const mine = ++checking;
    // the checks take seconds on a busy machine (the stability check's linear model)
    const wait = loading(`Checking the job on ${rigSel.value}: reach, sizing, stability…`, { id: "checks-loading" });
    clear(checksEl).append(wait);
    checksEl.setAttribute("aria-busy", "true");
    try {
      const { checks, el } = await checksCard(job.id, rigSel.value);
      if (!ctx.alive() || mine !== checking) return;
      wait.stop();
      checksEl.append(el);
      refused = checks.refused;
      override.hidden = !refused.length;
      override.querySelector("#override-why").textContent = refused.length ? `Queueing is refused by the ${refused.join(" and ")} check: a technician may override it with a reason.` : "";
    } catch (err) { if (mine === checking) { wait.stop(); checksEl.append(h("p", { class: "error" }, err.message)); } }
    finally { if (mine === checking) checksEl.removeAttribute("aria-busy"); }
  }
  rigSel.addEventListener("change", loadChecks);
  put(ctx.main, h("h1", {}, `Job: ${job.name}`), job.description ? h("p", {}, job.description) : null,
    can("technician") ? h("div", { class: "card actions", id: "start-card" }, h("label", { for: "run-rig" }, "Rig"), rigSel,
      start,
      robust, h("a", { class: "button secondary", href: `/jobs/${job.id}/edit`, id: "edit-job" }, "Edit"),
      h("button", { class: "secondary", onclick: retire }, job.retired ? "Restore" : "Retire")) : null,
    can("technician") ? override : null, checksEl,
    can("technician") ? lotForm : h("p", {}, h("a", { href: `/lots${qs({ job: job.id })}`, id: "job-lots" }, "Lots of this job")),
    h("div", { class: "card" }, dl([
      ["profile", profile ? h("a", { href: `/profiles/${profile.id}` }, `${profile.name} v${profile.version}`) : String(job.profile_id)],
      ["device model", h("span", {}, modelText, " (", h("a", { href: `/devices${qs({ model: job.device_model_id })}` }, "units"), ")")],
      ["device", device ? h("a", { href: `/devices/${device.id}` }, `${device.serial} (${device.model})`) : "none pinned: a run names its serial"],
      ["strategy", job.strategy], ["duration", fmtDuration(job.sequence_duration_s)], ["safety factor", String(job.safety_factor)], ["revision", String(job.revision)],
      ["criteria", h("ul", {}, job.criteria_text.map((t) => h("li", {}, t)))],
      ["golden run", job.golden_run_id != null ? h("a", { href: `/runs/${job.golden_run_id}`, id: "job-golden" }, `run ${job.golden_run_id}`) : "none (a technician marks one on a finished run's page)"],
    ])),
    h("h2", {}, "Sequence"), h("pre", {}, JSON.stringify(job.sequence, null, 2)),
    h("h2", {}, "Controller overrides"), h("pre", {}, JSON.stringify(job.controller_overrides, null, 2)),
    h("p", {}, h("a", { href: `/archive${qs({ job: job.id })}` }, "Runs of this job")));
  if (rigs.length) loadChecks();

  // the dialog is modal (nothing behind it can be clicked) and gives the focus back to the
  // button when it closes
  async function startRun() {
    // a job that pins a unit: its serial prefilled (selected: a scan replaces it)
    const run = await startRunDialog({ job, model, pinned: device, rigs, rig: rigSel.value, profile, serial: device ? device.serial : "", extra: overrides });
    if (run) navigate(`/runs/${run.id}`);
  }
  // the refusing checks overridden, when the technician ticked it (with the audited reason)
  function overrides() {
    if (!refused.length || !override.querySelector("#override-check").checked) return {};
    return { override_sizing: refused.includes("sizing"), override_stability: refused.includes("stability"),
      override_reason: override.querySelector("#override-reason").value };
  }
  // a lot: one run per serial (a line each; a scanner's Enter starts the next line), asked first
  async function startLot(e) {
    e.preventDefault();
    clearFieldErrors(lotForm);
    const lines = lotForm.serials.value.split("\n");
    const serials = []; const lineOf = [];
    lines.forEach((l, i) => { if (l.trim()) { serials.push(l.trim()); lineOf.push(i + 1); } });
    if (!serials.length) { showFieldErrors(lotForm, null, { extra: { serials: ["Scan or type one serial a line."] } }); return; }
    const rig = rigSel.value;
    const sure = await confirmDialog({ title: `Queue a lot of ${serials.length} unit(s) on ${rig}?`, confirm: "Queue the lot", cancel: "Back",
      body: [h("p", {}, h("strong", {}, "Each run pressurises the hydraulics and moves the valve,"), " one unit after the other: make sure each unit is mounted when its run starts."),
        dl([["job", job.name], ["device model", modelText], ["rig", rig], ["units", String(serials.length)],
          ["expected duration", `${fmtDuration(job.sequence_duration_s)} a unit`], ["serials", serials.join(", ")]])] });
    if (!sure) return;
    lotBtn.disabled = true;
    try {
      const body = { serials, rig, ...overrides() };
      const lotName = lotForm.querySelector("#lot-name").value.trim();
      if (lotName) body.name = lotName;
      const lot = await api(`/jobs/${job.id}/lots`, { method: "POST", body });
      navigate(`/lots/${lot.id}`);
    } catch (err) {
      lotBtn.disabled = false;
      // a serial refused: its line and the serial, next to the list
      const locate = (f, rest) => (f === "serials" && typeof rest[0] === "number" ? `line ${lineOf[rest[0]] ?? rest[0] + 1} (${serials[rest[0]] ?? "?"})` : null);
      if (err.status === 422) showFieldErrors(lotForm, err, { locate }); else banner(err.message);
    }
  }
  async function checkRobustness() {
    robust.disabled = true;
    try {
      const c = await api("/campaigns", { method: "POST", body: { job_id: job.id, name: `robustness of job ${job.name}` } });
      navigate(`/campaigns/${c.id}`);
    } catch (err) { banner(err.message); robust.disabled = false; }
  }
  async function retire() {
    try { await api(`/jobs/${job.id}/retire`, { method: "POST", body: { retired: !job.retired } }); navigate(location.pathname, { replace: true }); } catch (err) { banner(err.message); }
  }
}

export async function jobFormPage(ctx) {
  if (!can("technician")) { put(ctx.main, h("p", {}, "Your role cannot create or edit jobs.")); return; }
  const [job, profiles, devices, models] = await Promise.all([ctx.params[0] ? api(`/jobs/${ctx.params[0]}`) : null, all("/profiles", { latest: true }), all("/devices"), all("/device-models")]);
  if (!ctx.alive()) return;
  const pid = job?.profile_id ?? (Number(ctx.query.get("profile")) || profiles[0]?.id);
  // a job tests a device model and may pin one of its units (a new job: the first unit)
  const unit0 = job ? job.device_id : devices[0]?.id;
  const model0 = job?.device_model_id ?? devices[0]?.device_model_id ?? models[0]?.id;
  const form = h("form", { class: "grid card", id: "job-form" },
    field("Name", input("name", job?.name, { required: true })),
    field("Profile", select("profile_id", profiles.map((p) => [p.id, `${p.name} v${p.version}`]), pid)),
    field("Device model", select("device_model_id", models.map((m) => [m.id, `${m.model} (${m.manufacturer})`]), model0)),
    field("Pinned unit", select("device_id", [["", "none: each run names its serial"], ...devices.map((d) => [d.id, `${d.serial} (${d.model})`])], unit0 ?? ""), "the unit a run tests when it is started without a serial"),
    field("Strategy", select("strategy", STRATEGIES, job?.strategy ?? "pressure_limitation")),
    field("Description", textarea("description", job?.description, { style: "min-height:50px" })),
    field("Sequence (JSON list of steps)", textarea("sequence", JSON.stringify(job?.sequence ?? DEFAULT_SEQUENCE, null, 2)), "hold {duration_s}, ramp {target_deg, speed_deg_s}, stroke {speed_deg_s?, start_hold_s?, open_hold_s?}, cycles {count, dwell_s, steps?}, step {target_deg, settle_s}, step_series {positions_deg, step_sizes_pct, directions, settle_s}, ramp_loop {from_deg, to_deg, speed_deg_s}, prompt {message, timeout_s?} (waits for the operator's confirmation, the rig in its safe hold)"),
    h("div", { class: "wide", id: "sequence-tools" }),
    field("Safety factor (sizing)", input("safety_factor", job?.safety_factor ?? 1.25, { type: "number", step: "0.05", min: "1", max: "5" }), "each of the six torque points × this ≤ the device's rated torque"),
    field("Criteria (JSON)", textarea("criteria", JSON.stringify(job?.criteria ?? DEFAULT_CRITERIA, null, 2)), "torque_rms_error_pct, torque_peak_error_pct, stroke_time_s, final_position_error_deg, overshoot_deg, peak_pressure_bar; metrics: {name: {min?, max?, nominal?, tolerance?, marginal?}}"),
    field("Controller overrides (JSON)", textarea("controller_overrides", JSON.stringify(job?.controller_overrides ?? {}, null, 2), { style: "min-height:50px" }), "partial controller settings"),
    h("div", { class: "wide actions" }, h("button", { type: "submit", id: "job-save" }, job ? "Save" : "Create"), h("a", { href: job ? `/jobs/${job.id}` : "/jobs" }, "Cancel")));
  const preview = sequencePreview();
  const refresh = () => preview.update(Number(form.profile_id.value), form.sequence.value);
  form.querySelector("#sequence-tools").append(templateButtons(form.sequence, refresh), preview.el);
  form.sequence.addEventListener("input", refresh);
  form.profile_id.addEventListener("change", refresh);
  // a unit of another model cannot be pinned: choosing a model drops such a unit
  form.device_model_id.addEventListener("change", () => {
    const d = devices.find((x) => String(x.id) === form.device_id.value);
    if (d && String(d.device_model_id) !== form.device_model_id.value) form.device_id.value = "";
  });
  ctx.onCleanup(preview.destroy);
  refresh();
  form.addEventListener("submit", async (e) => {
    e.preventDefault(); clearFieldErrors(form);
    // every problem at once: all the JSON fields that do not parse (nothing is sent then),
    // else everything the API refuses, each at its field with the line of the JSON
    const { values, errors } = parseJsonFields(form, ["sequence", "criteria", "controller_overrides"]);
    const body = { name: form.name.value, description: form.description.value, profile_id: Number(form.profile_id.value),
      device_model_id: Number(form.device_model_id.value), device_id: form.device_id.value ? Number(form.device_id.value) : null,
      strategy: form.strategy.value, safety_factor: Number(form.safety_factor.value) };
    for (const [k, v] of Object.entries(values)) body[k] = v;
    const locate = (f, rest, d) => jsonLocate(form, f, rest, d);
    if (Object.keys(errors).length) { showFieldErrors(form, null, { extra: errors }); return; }
    try {
      const j = job ? await api(`/jobs/${job.id}`, { method: "PUT", body, headers: { "If-Match": `"${job.revision}"` } }) : await api("/jobs", { method: "POST", body });
      navigate(`/jobs/${j.id}`);
    } catch (err) { if (err.status === 422 || err.status === 409) showFieldErrors(form, err, { locate }); else banner(err.message); }
  });
  put(ctx.main, h("h1", {}, job ? `Edit job ${job.name}` : "New job"), form);
}

// where a detail points inside a JSON field, with the line of the JSON text it is on:
// "line 3, step 1 (ramp), target_deg"
function jsonLocate(form, field, rest, d) {
  const el = form.querySelector(`[name="${field}"]`);
  if (!el || el.tagName !== "TEXTAREA" || !rest.length) return null;
  const line = jsonLine(el.value, rest.filter((x, i) => !(typeof x === "string" && typeof rest[i - 1] === "number" && STEP_TYPES.has(x))));
  const at = whereIn(namedIn(rest, d));
  return line ? `line ${line}${at ? `, ${at}` : ""}` : at;
}

const STEP_TYPES = new Set(["hold", "ramp", "stroke", "cycles", "step", "step_series", "ramp_loop", "prompt"]);

// the 1-based line of the JSON text where the value at path (keys and indices) starts, or of
// the innermost part of the path that exists (a missing key: its object)
export function jsonLine(text, path) {
  let i = 0; let line = 1;
  const ws = () => { while (i < text.length && /\s/.test(text[i])) { if (text[i] === "\n") line++; i++; } };
  const str = () => { i++; let out = ""; while (i < text.length && text[i] !== '"') { if (text[i] === "\\") { out += text[i + 1]; i += 2; } else out += text[i++]; } i++; return out; };
  const skip = () => {
    ws();
    const c = text[i];
    if (c === '"') { str(); return; }
    if (c === "{" || c === "[") {
      const close = c === "{" ? "}" : "]"; i++; ws();
      while (i < text.length && text[i] !== close) {
        if (c === "{") { ws(); str(); ws(); i++; }
        skip(); ws(); if (text[i] === ",") i++; ws();
      }
      i++; return;
    }
    while (i < text.length && !/[,\]}\s]/.test(text[i])) i++;
  };
  let found = null;
  const walk = (depth) => {
    ws();
    found = line;
    if (depth === path.length) return;
    const want = path[depth];
    const c = text[i];
    if (c === "{" && typeof want === "string") {
      i++; ws();
      while (i < text.length && text[i] !== "}") {
        ws(); const key = str(); ws(); i++; ws();
        if (key === want) { walk(depth + 1); return; }
        skip(); ws(); if (text[i] === ",") i++; ws();
      }
    } else if (c === "[" && typeof want === "number") {
      i++; let k = 0; ws();
      while (i < text.length && text[i] !== "]") {
        if (k === want) { walk(depth + 1); return; }
        skip(); ws(); if (text[i] === ",") i++; ws(); k++;
      }
    }
  };
  try { walk(0); } catch { return found; }
  return found;
}
