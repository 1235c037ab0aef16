// One run: live while it runs (with the rig's interlocks); afterwards overlay plots (drag to
// zoom re-queries the trace at full resolution for the window), each with a caption in words,
// metrics, criteria, identity, downloads, the snapshot. An abort reason is said in plain words
// with what to do next, the technical reason beside it.
import { api, all, qs } from "../api.js";
import { h, put, clear, badge, fmtNum, fmtTime, fmtUnix, fmtDuration, dl, table } from "../dom.js";
import { timePlot, xyPlot, plotFigure, describeSeries, COLOURS } from "../plots.js";
import { liveRun } from "../live.js";
import { navigate } from "../router.js";
import { banner, can, confirmDialog } from "../ui.js";
import { testTypePlots } from "../quality.js";
import { abortReason } from "../errors.js";
import { interlockPanel, followRig } from "../interlocks.js";
import { startRunDialog } from "../start.js";

const TERMINAL = new Set(["finished", "aborted", "cancelled"]);
const MAX_POINTS = 4000;
export const runTiming = {};
window.__valverigRun = runTiming;

export async function runPage(ctx) {
  const id = Number(ctx.params[0]);
  const run = await api(`/runs/${id}`);
  if (!ctx.alive()) return;
  const snap = run.snapshot || {};
  const statusBadge = h("span", { id: "run-status" }, badge(run.status));
  const notValid = run.validity === "degraded" || run.validity === "invalid";
  put(ctx.main, h("h1", {}, `Run ${run.id} `, statusBadge, " ",
    run.verdict ? h("span", { class: `verdict ${run.verdict}`, id: "run-verdict" }, run.verdict.toUpperCase()) : null,
    // never a bare PASS for a measurement that was not valid (issue 18)
    run.verdict && notValid ? h("span", { class: `validity ${run.validity}`, id: "run-validity" }, ` — ${run.validity}`) : null,
    run.golden ? [" ", h("span", { class: "badge golden", id: "run-golden", title: "the golden run of its job: later runs of the job are compared with its signature" }, "golden run")] : null));
  if (notValid) put(ctx.main, validityBanner(run));
  const ident = identity(run, snap);
  put(ctx.main, ident);
  if (!TERMINAL.has(run.status)) {
    const panel = interlockPanel(null, { id: "run-interlocks" });
    const live = h("div", { id: "live" });
    put(ctx.main, h("div", { class: "card" }, panel), live);
    ctx.onCleanup(followRig(run.rig, panel));
    ctx.onCleanup(liveRun(live, run, {
      onStatus: (s) => {
        clear(statusBadge).append(badge(s.status));
        // filled while it runs: the times the worker records as they happen
        ident.querySelector("#run-started").textContent = fmtTime(s.started_at);
        ident.querySelector("#run-ended").textContent = fmtTime(s.finished_at);
      },
      onEnd: () => { if (ctx.alive()) navigate(location.pathname, { replace: true }); },
    }));
    return;
  }
  if (run.abort_reason) put(ctx.main, abortCard(run));
  if (can("technician")) put(ctx.main, nextCard(run));
  if (run.status === "finished" && can("technician")) put(ctx.main, goldenCard(run, snap));
  const downloads = h("div", { class: "actions", id: "downloads" },
    h("a", { class: "button secondary", href: `/api/v1/runs/${id}/trace.csv`, download: "", id: "dl-csv" }, "Trace CSV"),
    h("a", { class: "button secondary", href: `/api/v1/runs/${id}/trace.mf4`, download: "", id: "dl-mf4" }, "MDF4"),
    h("a", { class: "button secondary", href: `/api/v1/runs/${id}/can.blf`, download: "", id: "dl-blf" }, "CAN log (BLF)"),
    h("a", { class: "button secondary", href: `/api/v1/runs/${id}/report.pdf`, download: "", id: "dl-pdf" }, "PDF report"));
  const hashes = h("div", { class: "muted", id: "artifact-hashes" });
  put(ctx.main, h("h2", {}, "Downloads"), downloads, hashes);
  loadHashes(id, hashes);
  downloads.querySelector("#dl-pdf").addEventListener("click", () => setTimeout(() => loadHashes(id, hashes), 3000));
  const plotsEl = h("div", { class: "plots", id: "run-plots" });
  const reset = h("button", { class: "secondary", id: "zoom-reset", disabled: true }, "Reset zoom");
  put(ctx.main, h("h2", {}, "Measured against reference"),
    h("div", { class: "actions" }, h("span", { class: "muted" }, "Drag across a time plot to zoom: the window is fetched again at full resolution."), reset),
    plotsEl);
  put(ctx.main, results(run), h("h2", {}, "Loop timing"), loopTiming(run.loop_timing),
    h("h2", {}, "Snapshot it ran with"),
    h("details", { id: "snapshot" }, h("summary", {}, "profile, device, sequence, criteria, controller, rig"), h("pre", {}, JSON.stringify(snap, null, 2))));
  const plots = await tracePlots(ctx, id, plotsEl, reset, run);
  ctx.onCleanup(() => plots.forEach((u) => u.destroy()));
  const tt = h("div", { id: "test-type-results" });
  put(ctx.main, tt);
  try {
    const extra = await testTypePlots(id, { ...(run.metrics || {}), _span_deg: (snap.profile || {}).run_deg }, tt);
    if (!ctx.alive()) { extra.forEach((u) => u.destroy()); return; }
    ctx.onCleanup(() => extra.forEach((u) => u.destroy()));
  } catch (err) { tt.append(h("p", { class: "error" }, err.message)); }
}

// After a run: the next unit of the same job on the same rig (the start dialog with an empty
// serial, focused for the scanner), or the same unit again; both ask in the start dialog.
function nextCard(run) {
  const next = h("button", { id: "next-unit", "aria-haspopup": "dialog", onclick: () => again(next, "") }, "Next unit…");
  const same = h("button", { class: "secondary", id: "run-again", "aria-haspopup": "dialog", onclick: () => again(same, run.serial ?? "") },
    `Run again${run.serial ? ` (${run.serial})` : ""}…`);
  async function again(btn, serial) {
    btn.disabled = true;
    try {
      const [job, rigs] = await Promise.all([api(`/jobs/${run.job_id}`), all("/rigs")]);
      const [model, pinned] = await Promise.all([api(`/device-models/${job.device_model_id}`).catch(() => null),
        job.device_id != null ? api(`/devices/${job.device_id}`).catch(() => null) : null]);
      btn.disabled = false;
      btn.focus();
      const started = await startRunDialog({ job, model, pinned, rigs, rig: run.rig, serial });
      if (started) navigate(`/runs/${started.id}`);
    } catch (err) { banner(err.message); } finally { btn.disabled = false; }
  }
  return h("div", { class: "card actions", id: "next-card", role: "group", "aria-label": "Test another unit" },
    next, same, h("span", { class: "muted" }, `job ${(run.snapshot?.job || {}).name || run.job_id} on ${run.rig}`),
    run.lot_id != null ? h("a", { href: `/lots/${run.lot_id}`, id: "run-lot" }, `lot ${run.lot_id}`) : null);
}

export function validityBanner(run) {
  const invalid = run.validity === "invalid";
  return h("div", { class: `card ${invalid ? "error" : "warning"}`, id: "validity-banner", role: "note" },
    h("p", {}, h("strong", { id: "verdict-label" }, run.verdict_label || `${run.validity}`)),
    h("p", {}, invalid
      ? "The measurement behind this result is invalid: do not use the verdict as a quality record; run the unit again."
      : "The measurement behind this result is degraded: the verdict stands, but say so when you file it."),
    h("ul", { id: "validity-reasons" }, ...(run.validity_reasons || []).map((r) => h("li", {}, r))));
}

// Mark the run as its job's golden run (or unmark it): later runs of the job report their
// signature deviation from it.
function goldenCard(run, snap) {
  const job = (snap.job || {}).name || `job ${run.job_id}`;
  async function change(mark) {
    const sure = await confirmDialog({
      title: mark ? `Make run ${run.id} the golden run of ${job}?` : `Stop comparing with run ${run.id}?`,
      confirm: mark ? "Mark as golden run" : "Unmark golden run", cancel: "Back",
      body: [h("p", {}, mark
        ? "Runs of the job queued from now on report their torque-angle signature's deviation from this run (signature_deviation_pct); the job's previous golden run, if any, is replaced."
        : "Runs of the job queued from now on are not compared with a golden run until another is marked.")] });
    if (!sure) return;
    try {
      await api(`/runs/${run.id}/golden`, { method: mark ? "POST" : "DELETE" });
      navigate(location.pathname, { replace: true });
      banner(mark ? `Run ${run.id} is now the golden run of ${job}.` : `Run ${run.id} is no longer the golden run of ${job}.`, "info");
    } catch (err) { banner(err.message); }
  }
  return h("div", { class: "card actions", id: "golden-card" },
    run.golden
      ? [h("span", {}, `This is the golden run of ${job}.`), h("button", { class: "secondary", id: "unmark-golden", onclick: () => change(false) }, "Unmark golden run")]
      : [h("button", { id: "mark-golden", onclick: () => change(true) }, "Mark as golden run"),
        h("span", { class: "muted" }, "later runs of the job are then compared with this run's torque-angle signature")],
    h("a", { href: `/devices/${run.device_id}/history`, id: "unit-history-link" }, "the unit's history and signature"));
}

export function abortCard(run) {
  const a = abortReason(run.abort_reason);
  const cancelled = run.status === "cancelled";
  return h("div", { class: `card ${cancelled ? "" : "error"}`, id: "abort-reason", role: "note" },
    h("p", {}, h("strong", {}, cancelled ? "Cancelled: " : "Aborted: "), h("span", { id: "abort-plain" }, a.plain)),
    a.next ? h("p", { id: "abort-next" }, h("strong", {}, "What to do: "), a.next) : null,
    a.plain !== a.technical ? h("p", { class: "muted" }, "Technical reason: ", h("code", { id: "abort-technical" }, a.technical)) : null,
    h("p", { class: "muted" }, "The rig was put in its safe state first (relief open, valves in their float centre)."));
}

function identity(run, snap) {
  const dev = snap.device || {}; const prof = snap.profile || {}; const job = snap.job || {};
  return h("div", { class: "card", id: "run-identity" }, dl([
    ["device", h("span", {}, h("a", { href: `/devices/${run.device_id}` }, dev.serial || `device ${run.device_id}`), dev.model ? ` (${dev.model})` : "")],
    ["profile", h("a", { href: `/profiles/${run.profile_id}` }, `${prof.name || "profile"} v${prof.version ?? "?"}`)],
    ["job", h("a", { href: `/jobs/${run.job_id}` }, job.name || `job ${run.job_id}`)],
    ["rig", run.rig], ["strategy", run.strategy], ["operator", run.operator || "–"],
    ["queued", fmtTime(run.queued_at)], ["started", h("span", { id: "run-started" }, fmtTime(run.started_at))],
    ["ended", h("span", { id: "run-ended" }, fmtTime(run.finished_at))],
    ["expected duration", fmtDuration(run.expected_duration_s)],
    ["software", `valverig ${run.software_version}${snap.dbc_version ? `, DBC ${snap.dbc_version}` : ""}`],
    ["calibration", h("span", { id: "run-calibration", class: run.calibration_expired ? "error" : "" }, run.calibration_state
      ? `${run.calibration_state}${run.calibration_expired ? " — made on an EXPIRED calibration: " + ((snap.calibration || {}).expired_sensors || []).join(", ") : ""}` : "not recorded")],
    ...(run.checks_overridden && run.checks_overridden.length ? [["checks overridden", h("span", { class: "error", id: "run-overridden" }, `${run.checks_overridden.join(", ")}: ${(snap.checks || {}).override_reason || ""}`)]] : []),
  ]));
}

async function loadHashes(id, el) {
  try {
    const arts = await api(`/runs/${id}/artifacts`);
    clear(el).append(...arts.map((a) => h("div", { class: "hash" }, `${a.kind}: ${a.size_bytes} bytes, SHA-256 `, h("code", { dataset: { kind: a.kind } }, a.sha256 || "–"))));
  } catch (err) { clear(el).append(err.message); }
}

function results(run) {
  const m = run.metrics || {};
  const judged = run.status === "finished";
  const rows = Object.entries(m).filter(([, v]) => v !== null && !(Array.isArray(v) && !v.length) && !(typeof v === "object" && !Array.isArray(v)) && !(Array.isArray(v) && v.some((x) => x && typeof x === "object")));
  const metrics = rows.length
    ? table(["metric", "value"], rows.map(([k, v]) => h("tr", {}, h("td", {}, k), h("td", { class: "num" }, Array.isArray(v) ? v.map((x) => fmtNum(x)).join(", ") : fmtNum(v)))), { id: "metrics" })
    : h("p", { class: "muted" }, "No metrics (the run did not finish).");
  const cr = run.criteria_results || [];
  const limit = (l) => (l && typeof l === "object" ? Object.entries(l).filter(([, v]) => v !== null).map(([k, v]) => `${k} ${v}`).join(", ") : String(l ?? ""));
  const criteria = cr.length
    ? table(["criterion", "limit", "value", "outcome"], cr.map((c) => h("tr", { class: `outcome-${c.outcome}` },
      h("td", {}, c.description || c.name), h("td", {}, limit(c.limit)), h("td", { class: "num" }, fmtNum(c.value)), h("td", {}, badge(c.outcome)))), { id: "criteria" })
    : h("p", { class: "muted" }, judged ? "No criteria results (the job has no criteria)." : "Not judged: the run did not finish.");
  const sd = m.signature_deviation;
  const signature = sd && typeof sd === "object"
    ? h("p", { id: "signature-deviation", class: sd.reason ? "muted" : "" },
      `Signature deviation${sd.golden_run_id != null ? ` from the golden run ${sd.golden_run_id}` : ""}: `,
      sd.reason ? `not measured (${sd.reason}).`
        : `${fmtNum(sd.deviation_pct, 3)} % of the maximum torque (opening ${fmtNum(sd.opening_pct, 3)} %, closing ${fmtNum(sd.closing_pct, 3)} %, over ${sd.bins} angle bins of ${fmtNum(sd.bin_deg)} deg).`,
      sd.golden_run_id != null ? [" ", h("a", { href: `/runs/${sd.golden_run_id}` }, "the golden run")] : null)
    : null;
  return h("div", {}, h("h2", {}, judged ? "Metrics" : "Metrics (partial: the run did not finish, so they are not judged)"), metrics, signature,
    h("h2", {}, "Criteria"), criteria);
}

function loopTiming(lt) {
  if (!lt) return h("p", { class: "muted", id: "loop-timing" }, "No loop-timing statistics (recorded by real-time runs only).");
  const value = (k, v) => {
    if (k === "t0_unix_s") return fmtUnix(v);
    return typeof v === "object" && v !== null ? JSON.stringify(v) : fmtNum(v);
  };
  const label = (k) => (k === "t0_unix_s" ? "sequence start (t = 0)" : k);
  return table(["statistic", "value"], Object.entries(lt).map(([k, v]) => h("tr", {}, h("td", {}, label(k)),
    h("td", { class: k === "t0_unix_s" ? "time" : "num", dataset: { stat: k } }, value(k, v)))), { id: "loop-timing" });
}

async function tracePlots(ctx, id, plotsEl, reset, run) {
  runTiming.requested = performance.now();
  let w;
  try { w = await api(`/runs/${id}/trace${qs({ max_points: MAX_POINTS })}`); } catch (err) {
    plotsEl.append(h("p", { class: "muted" }, err.status === 404 ? "No trace was recorded." : err.message)); return [];
  }
  if (!ctx.alive()) return [];
  runTiming.arrived = performance.now();
  const ch = w.channels; const u = w.units;
  if (!ch.time_s || !ch.time_s.length) { plotsEl.append(h("p", { class: "muted" }, "No trace was recorded.")); return []; }
  const has = (c) => Array.isArray(ch[c]) && ch[c].some((v) => v !== null);
  const m = run.metrics || {};
  const span = `${fmtNum(ch.time_s[0], 3)} to ${fmtNum(ch.time_s[ch.time_s.length - 1], 3)} s`;
  const mk = (title, pid, caption) => { const f = plotFigure(title, pid, { caption }); plotsEl.append(f.fig); return f.el; };
  const sets = [
    ["Torque against time", "plot-torque", [["torque_ref_nm", "reference Mref", COLOURS.ref, 2], ["torque_nm", "measured M", COLOURS.meas, 1]], `torque [${u.torque_nm || "N·m"}]`,
      typeof m.torque_rms_error_pct === "number" ? `; RMS error ${fmtNum(m.torque_rms_error_pct, 3)} % and peak error ${fmtNum(m.torque_peak_error_pct, 3)} % of the maximum torque` : ""],
    ["Angle and setpoint", "plot-angle", [["angle_deg", "angle", COLOURS.angle, 1.2], ["setpoint_deg", "setpoint", COLOURS.setpoint, 1.2]], "angle [deg]",
      typeof m.final_position_error_deg === "number" ? `; final position error ${fmtNum(m.final_position_error_deg, 3)} deg` : ""],
    ["Pressure and pressure reference", "plot-pressure", [["pressure_bar", "pressure", COLOURS.pressure, 1.2], ["pressure_ref_bar", "pressure reference", COLOURS.pressureRef, 1.2],
      ["supply_pressure_bar", "supply", COLOURS.extra[0], 1]], "pressure [bar]", typeof m.peak_pressure_bar === "number" ? `; peak ${fmtNum(m.peak_pressure_bar, 4)} bar` : ""],
    ["Chamber pressures", "plot-chambers", [["pressure_cap_bar", "cap", COLOURS.extra[1], 1], ["pressure_annulus_bar", "annulus", COLOURS.extra[2], 1]], "pressure [bar]", ""],
  ].map(([title, pid, series, yLabel, extra]) => [title, pid, series.filter(([c]) => has(c)), yLabel, extra]).filter(([, , s]) => s.length);
  const plots = [];
  let zoomed = false;
  async function zoom(t0, t1) {
    try {
      const z = await api(`/runs/${id}/trace${qs({ max_points: MAX_POINTS, t0_s: t0, t1_s: t1 })}`);
      if (!ctx.alive()) return;
      setAll(z.channels);
      zoomed = true; reset.disabled = false;
      plotsEl.dataset.window = `${t0.toFixed(3)}-${t1.toFixed(3)}`;
      plotsEl.dataset.decimated = String(z.decimated);
    } catch (err) { banner(err.message); }
  }
  const timeSeries = [];
  for (const [title, pid, series, yLabel, extra] of sets) {
    const data = [ch.time_s, ...series.map(([c]) => ch[c])];
    const caption = `${span}: ${describeSeries(series.map(([c, label]) => [label, ch[c], u[c]]))}${extra}.`;
    const p = timePlot(mk(title, pid, caption), { yLabel, sync: `run${id}`, onZoom: zoom, data, series: series.map(([, label, stroke, width]) => ({ label, stroke, width })) });
    plots.push(p); timeSeries.push(series.map(([c]) => c));
  }
  const xySeries = [["torque_ref_nm", "reference Mref", COLOURS.ref, 2], ["torque_nm", "measured M", COLOURS.meas, 1]].filter(([c]) => has(c));
  const xyCaption = `valve angle ${describeSeries([["", ch.angle_deg, "deg"]]).replace(/^: /, "")}; ${describeSeries(xySeries.map(([c, label]) => [label, ch[c], u[c]]))}.`;
  const xy = xyPlot(mk("Torque against valve angle", "plot-torque-angle", xyCaption), { xLabel: "valve angle [deg]", yLabel: "torque [N·m]",
    series: xySeries.map(([, label, stroke, width]) => ({ label, stroke, width })), data: [null, ...xySeries.map(([c]) => [ch.angle_deg, ch[c]])] });
  plotsEl.insertBefore(plotsEl.lastChild, plotsEl.children[1]);
  plots.push(xy);
  function setAll(c) {
    timeSeries.forEach((names, i) => plots[i].setData([c.time_s, ...names.map((n) => c[n])]));
    xy.setData([null, ...xySeries.map(([n]) => [c.angle_deg, c[n]])]);
  }
  reset.addEventListener("click", () => { if (zoomed) { setAll(ch); zoomed = false; reset.disabled = true; delete plotsEl.dataset.window; } });
  plotsEl.dataset.decimated = String(w.decimated);
  requestAnimationFrame(() => requestAnimationFrame(() => { runTiming.drawn = performance.now(); plotsEl.dataset.ready = "1"; }));
  return plots;
}
