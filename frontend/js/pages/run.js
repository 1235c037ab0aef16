// One run: live while it runs; afterwards overlay plots (drag to zoom re-queries the trace at
// full resolution for the window), metrics, criteria, identity, downloads, the snapshot.
import { api, qs } from "../api.js";
import { h, clear, badge, fmtNum, fmtTime, fmtDuration, dl, table } from "../dom.js";
import { timePlot, xyPlot, COLOURS } from "../plots.js";
import { liveRun } from "../live.js";
import { navigate } from "../router.js";
import { banner } from "../ui.js";
import { testTypePlots } from "../quality.js";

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
  ctx.main.append(h("h1", {}, `Run ${run.id} `, statusBadge, " ",
    run.verdict ? h("span", { class: `verdict ${run.verdict}`, id: "run-verdict" }, run.verdict.toUpperCase()) : null));
  ctx.main.append(identity(run, snap));
  if (!TERMINAL.has(run.status)) {
    const live = h("div", { id: "live" });
    ctx.main.append(live);
    ctx.onCleanup(liveRun(live, run, {
      onStatus: (s) => clear(statusBadge).append(badge(s.status)),
      onEnd: () => { if (ctx.alive()) navigate(location.pathname, { replace: true }); },
    }));
    return;
  }
  if (run.abort_reason) ctx.main.append(h("div", { class: "card error", id: "abort-reason" }, h("strong", {}, "Abort reason: "), run.abort_reason));
  const downloads = h("div", { class: "actions", id: "downloads" },
    h("a", { class: "button secondary", href: `/api/v1/runs/${id}/trace.csv`, download: "", id: "dl-csv" }, "Trace CSV"),
    h("a", { class: "button secondary", href: `/api/v1/runs/${id}/trace.mf4`, download: "", id: "dl-mf4" }, "MDF4"),
    h("a", { class: "button secondary", href: `/api/v1/runs/${id}/can.blf`, download: "", id: "dl-blf" }, "CAN log (BLF)"),
    h("a", { class: "button secondary", href: `/api/v1/runs/${id}/report.pdf`, download: "", id: "dl-pdf" }, "PDF report"));
  const hashes = h("div", { class: "muted", id: "artifact-hashes" });
  ctx.main.append(h("h2", {}, "Downloads"), downloads, hashes);
  loadHashes(id, hashes);
  downloads.querySelector("#dl-pdf").addEventListener("click", () => setTimeout(() => loadHashes(id, hashes), 3000));
  const plotsEl = h("div", { class: "plots", id: "run-plots" });
  const reset = h("button", { class: "secondary", id: "zoom-reset", disabled: true }, "Reset zoom");
  ctx.main.append(h("h2", {}, "Measured against reference"),
    h("div", { class: "actions" }, h("span", { class: "muted" }, "Drag across a time plot to zoom: the window is fetched again at full resolution."), reset),
    plotsEl);
  ctx.main.append(results(run), h("h2", {}, "Loop timing"), loopTiming(run.loop_timing),
    h("h2", {}, "Snapshot it ran with"),
    h("details", { id: "snapshot" }, h("summary", {}, "profile, device, sequence, criteria, controller, rig"), h("pre", {}, JSON.stringify(snap, null, 2))));
  const plots = await tracePlots(ctx, id, plotsEl, reset);
  ctx.onCleanup(() => plots.forEach((u) => u.destroy()));
  const tt = h("div", { id: "test-type-results" });
  ctx.main.append(tt);
  try {
    const extra = await testTypePlots(id, { ...(run.metrics || {}), _span_deg: (snap.profile || {}).run_deg }, tt);
    if (!ctx.alive()) { extra.forEach((u) => u.destroy()); return; }
    ctx.onCleanup(() => extra.forEach((u) => u.destroy()));
  } catch (err) { tt.append(h("p", { class: "error" }, err.message)); }
}

function identity(run, snap) {
  const dev = snap.device || {}; const prof = snap.profile || {}; const job = snap.job || {};
  return h("div", { class: "card", id: "run-identity" }, dl([
    ["device", h("span", {}, h("a", { href: `/devices/${run.device_id}` }, dev.serial || `device ${run.device_id}`), ` (${dev.model || ""})`)],
    ["profile", h("a", { href: `/profiles/${run.profile_id}` }, `${prof.name || "profile"} v${prof.version ?? "?"}`)],
    ["job", h("a", { href: `/jobs/${run.job_id}` }, job.name || `job ${run.job_id}`)],
    ["rig", run.rig], ["strategy", run.strategy], ["operator", run.operator || "–"],
    ["queued", fmtTime(run.queued_at)], ["started", fmtTime(run.started_at)], ["ended", fmtTime(run.finished_at)],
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
    clear(el).append(...arts.map((a) => h("div", {}, `${a.kind}: ${a.size_bytes} bytes, SHA-256 `, h("code", { dataset: { kind: a.kind } }, a.sha256 || "–"))));
  } catch (err) { clear(el).append(err.message); }
}

function results(run) {
  const m = run.metrics || {};
  const metrics = Object.keys(m).length
    ? table(["metric", "value"], Object.entries(m).filter(([, v]) => v !== null && !(Array.isArray(v) && !v.length) && !(typeof v === "object" && !Array.isArray(v)) && !(Array.isArray(v) && v.some((x) => x && typeof x === "object"))).map(([k, v]) => h("tr", {}, h("td", {}, k), h("td", { class: "num" }, Array.isArray(v) ? v.map((x) => fmtNum(x)).join(", ") : fmtNum(v)))), { id: "metrics" })
    : h("p", { class: "muted" }, "No metrics (the run did not finish).");
  const cr = run.criteria_results || [];
  const limit = (l) => (l && typeof l === "object" ? Object.entries(l).filter(([, v]) => v !== null).map(([k, v]) => `${k} ${v}`).join(", ") : String(l ?? ""));
  const criteria = cr.length
    ? table(["criterion", "limit", "value", "outcome"], cr.map((c) => h("tr", { class: `outcome-${c.outcome}` },
      h("td", {}, c.description || c.name), h("td", {}, limit(c.limit)), h("td", { class: "num" }, fmtNum(c.value)), h("td", {}, badge(c.outcome)))), { id: "criteria" })
    : h("p", { class: "muted" }, "No criteria results.");
  return h("div", {}, h("h2", {}, "Metrics"), metrics, h("h2", {}, "Criteria"), criteria);
}

function loopTiming(lt) {
  if (!lt) return h("p", { class: "muted", id: "loop-timing" }, "No loop-timing statistics (recorded by real-time runs only).");
  return table(["statistic", "value"], Object.entries(lt).map(([k, v]) => h("tr", {}, h("td", {}, k), h("td", { class: "num" }, typeof v === "object" ? JSON.stringify(v) : fmtNum(v)))), { id: "loop-timing" });
}

async function tracePlots(ctx, id, plotsEl, reset) {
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
  const mk = (title, pid) => { const el = h("div", {}); plotsEl.append(h("div", { class: "plot", id: pid }, h("h3", {}, title), el)); return el; };
  const sets = [
    ["Torque against time", "plot-torque", [["torque_ref_nm", "reference Mref", COLOURS.ref, 2], ["torque_nm", "measured M", COLOURS.meas, 1]], `torque [${u.torque_nm || "N·m"}]`],
    ["Angle and setpoint", "plot-angle", [["angle_deg", "angle", COLOURS.angle, 1.2], ["setpoint_deg", "setpoint", COLOURS.setpoint, 1.2]], "angle [deg]"],
    ["Pressure and pressure reference", "plot-pressure", [["pressure_bar", "pressure", COLOURS.pressure, 1.2], ["pressure_ref_bar", "pressure reference", COLOURS.pressureRef, 1.2],
      ["supply_pressure_bar", "supply", COLOURS.extra[0], 1]], "pressure [bar]"],
    ["Chamber pressures", "plot-chambers", [["pressure_cap_bar", "cap", COLOURS.extra[1], 1], ["pressure_annulus_bar", "annulus", COLOURS.extra[2], 1]], "pressure [bar]"],
  ].map(([title, pid, series, yLabel]) => [title, pid, series.filter(([c]) => has(c)), yLabel]).filter(([, , s]) => s.length);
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
  for (const [title, pid, series, yLabel] of sets) {
    const data = [ch.time_s, ...series.map(([c]) => ch[c])];
    const p = timePlot(mk(title, pid), { yLabel, sync: `run${id}`, onZoom: zoom, data, series: series.map(([, label, stroke, width]) => ({ label, stroke, width })) });
    plots.push(p); timeSeries.push(series.map(([c]) => c));
  }
  const xySeries = [["torque_ref_nm", "reference Mref", COLOURS.ref, 2], ["torque_nm", "measured M", COLOURS.meas, 1]].filter(([c]) => has(c));
  const xy = xyPlot(mk("Torque against valve angle", "plot-torque-angle"), { xLabel: "valve angle [deg]", yLabel: "torque [N·m]",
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
