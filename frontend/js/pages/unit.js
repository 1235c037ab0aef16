// One unit's history and signature (issue 17, item 5): every run of the unit (GET
// /devices/{id} lists them), the trend of a chosen metric over time, and the torque-against-
// angle signature of a chosen run overlaid on its job's golden run (or, for a job without one,
// on the profile's reference Mref(angle)). Each plot has its caption in words.
import { api, qs } from "../api.js";
import { h, put, clear, badge, fmtNum, fmtTime, table } from "../dom.js";
import { uPlot, xyPlot, plotFigure, describeSeries, COLOURS } from "../plots.js";
import { select } from "../ui.js";

const MAX_RUNS = 500;
const MAX_POINTS = 4000;
const PREFERRED = ["signature_deviation_pct", "torque_rms_error_pct", "torque_peak_error_pct", "stroke_time_max_s"];

export async function unitPage(ctx) {
  const id = Number(ctx.params[0]);
  const dev = await api(`/devices/${id}${qs({ runs_limit: MAX_RUNS })}`);
  if (!ctx.alive()) return;
  const runs = dev.runs.items;
  put(ctx.main, h("h1", {}, `Unit ${dev.serial}`),
    h("p", {}, `${dev.model}, ${dev.manufacturer}. `, h("a", { href: `/devices/${dev.id}`, id: "unit-edit" }, "Device details"), " · ",
      h("a", { href: `/archive${qs({ device: dev.id })}` }, "in the archive")),
    h("h2", {}, `Runs (${dev.runs.total})`),
    dev.runs.total > runs.length ? h("p", { class: "muted", id: "unit-runs-more" }, `The newest ${runs.length} of ${dev.runs.total} runs; the archive lists them all.`) : null,
    runs.length ? runsTable(runs) : h("p", { class: "muted", id: "unit-no-runs" }, "This unit has no runs yet."));
  if (!runs.length) return;
  const plots = [];
  ctx.onCleanup(() => plots.forEach((u) => u.destroy()));

  // the trend of one metric over the unit's runs
  const names = metricNames(runs);
  if (names.length) {
    const metricSel = select("metric", names.map((n) => [n, n]), names[0], { id: "trend-metric" });
    const fig = plotFigure("Metric over time", "plot-trend", { level: "h3" });
    put(ctx.main, h("h2", {}, "Trend"), h("div", { class: "actions" }, h("label", { for: "trend-metric" }, "Metric"), metricSel), fig.fig);
    let trend = null;
    const draw = () => {
      if (trend) { trend.destroy(); plots.splice(plots.indexOf(trend), 1); }
      trend = trendPlot(fig, runs, metricSel.value);
      plots.push(trend);
    };
    metricSel.addEventListener("change", draw);
    draw();
  }

  // the signature of one run against its job's golden run (or the profile's reference)
  const finished = runs.filter((r) => r.status === "finished");
  if (!finished.length) { put(ctx.main, h("h2", {}, "Signature"), h("p", { class: "muted" }, "No run of this unit has finished yet.")); return; }
  const runSel = select("run", finished.map((r) => [r.id, `run ${r.id} (${fmtTime(r.queued_at)})${r.golden ? ", golden" : ""}`]), finished[0].id, { id: "signature-run" });
  const sigFig = plotFigure("Torque against valve angle", "plot-signature", { level: "h3" });
  const note = h("p", { class: "muted", id: "signature-note" });
  const sig = h("div", { id: "signature" }, sigFig.fig, note);
  put(ctx.main, h("h2", {}, "Signature"), h("div", { class: "actions" }, h("label", { for: "signature-run" }, "Run"), runSel), sig);
  let sigPlot = null;
  let drawing = 0;
  async function drawSignature() {
    const mine = ++drawing;
    delete sig.dataset.ready;
    const run = finished.find((r) => String(r.id) === String(runSel.value));
    try {
      const got = await signatureData(run);
      if (!ctx.alive() || mine !== drawing) return;
      if (sigPlot) { sigPlot.destroy(); plots.splice(plots.indexOf(sigPlot), 1); }
      clear(sigFig.el);
      sigPlot = xyPlot(sigFig.el, { xLabel: "valve angle [deg]", yLabel: "torque [N·m]", series: got.series, data: [null, ...got.data] });
      plots.push(sigPlot);
      sigFig.caption.textContent = got.caption;
      note.textContent = got.note;
      sig.dataset.against = got.against;
      sig.dataset.run = String(run.id);
    } catch (err) {
      if (mine === drawing) { sigFig.caption.textContent = `The signature of run ${run.id} cannot be shown: ${err.message}`; note.textContent = ""; }
    } finally { if (mine === drawing) sig.dataset.ready = "1"; }
  }
  runSel.addEventListener("change", drawSignature);
  await drawSignature();
}

function runsTable(runs) {
  const metric = (r, k) => h("td", { class: "num" }, fmtNum(r.metrics[k]));
  return table(["run", "job", "status", "verdict", "queued", "torque RMS error [%]", "signature deviation [%]", "golden"], runs.map((r) => h("tr", { dataset: { run: r.id } },
    h("td", {}, h("a", { href: `/runs/${r.id}` }, `run ${r.id}`)), h("td", {}, h("a", { href: `/jobs/${r.job_id}` }, `job ${r.job_id}`)),
    h("td", {}, badge(r.status)), h("td", {}, r.verdict ? badge(r.verdict) : "–"), h("td", { class: "time" }, fmtTime(r.queued_at)),
    metric(r, "torque_rms_error_pct"), metric(r, "signature_deviation_pct"),
    h("td", {}, r.golden ? h("span", { class: "badge golden" }, "golden") : "–"))), { id: "unit-runs" });
}

// the metrics any run measured (a number), the usual ones first
function metricNames(runs) {
  const seen = new Set();
  for (const r of runs) for (const [k, v] of Object.entries(r.metrics || {})) if (typeof v === "number") seen.add(k);
  return [...PREFERRED.filter((k) => seen.has(k)), ...[...seen].filter((k) => !PREFERRED.includes(k)).sort()];
}

// [lo, hi] of the values with 5 % of their span on each side; a span of zero is padded by
// `least` (and, for a value scale, 10 % of the value; a time is padded by `least` alone)
function padded(values, least, { time = false } = {}) {
  if (!values.length) return [0, 1];
  const lo = Math.min(...values); const hi = Math.max(...values);
  const pad = hi > lo ? 0.05 * (hi - lo) : Math.max(least, time ? 0 : 0.1 * Math.abs(hi));
  return [lo - pad, hi + pad];
}

function trendPlot(fig, runs, name) {
  const pts = runs.filter((r) => typeof r.metrics[name] === "number")
    .map((r) => [Date.parse(r.started_at || r.queued_at) / 1000, r.metrics[name]]).sort((a, b) => a[0] - b[0]);
  const xs = pts.map((p) => p[0]); const ys = pts.map((p) => p[1]);
  const el = clear(fig.el);
  const u = new uPlot({
    width: Math.max(280, Math.floor(el.clientWidth || el.parentElement?.clientWidth || 600) - 4), height: 240,
    // the runs' span, padded (one run, or runs of one value, would give an empty range)
    scales: { x: { time: true, range: padded(xs, 3600, { time: true }) }, y: { range: padded(ys, 1) } },
    series: [{ label: "time" }, { label: name, stroke: COLOURS.meas, width: 1.5, points: { show: true, size: 7, fill: COLOURS.meas } }],
    axes: [{ label: "run started", size: 40 }, { label: name, size: 60 }],
    legend: { live: true },
  }, [xs, ys], el);
  fig.caption.textContent = pts.length
    ? `${name} of ${pts.length} run${pts.length === 1 ? "" : "s"} from ${fmtTime(new Date(xs[0] * 1000).toISOString())} to ${fmtTime(new Date(xs[xs.length - 1] * 1000).toISOString())}; ${describeSeries([[name, ys, ""]])}.`
    : `No run measured ${name}.`;
  return u;
}

async function strokeTrace(runId) {
  const w = await api(`/runs/${runId}/trace${qs({ channels: "angle_deg,torque_nm", max_points: MAX_POINTS })}`);
  return [w.channels.angle_deg || [], w.channels.torque_nm || []];
}

// what the chosen run is drawn against: its job's golden run, else the profile's Mref
async function signatureData(run) {
  const job = await api(`/jobs/${run.job_id}`);
  const mine = await strokeTrace(run.id);
  const series = [{ label: `run ${run.id} measured M`, stroke: COLOURS.meas, width: 1 }];
  const data = [mine];
  const m = run.metrics || {};
  const dev = typeof m.signature_deviation_pct === "number" ? `; signature deviation ${fmtNum(m.signature_deviation_pct, 3)} % of the maximum torque` : "";
  if (job.golden_run_id !== null && job.golden_run_id !== undefined && job.golden_run_id !== run.id) {
    const gold = await strokeTrace(job.golden_run_id);
    series.unshift({ label: `golden run ${job.golden_run_id}`, stroke: COLOURS.ref, width: 2 });
    data.unshift(gold);
    return { series, data, against: "golden",
      caption: `Run ${run.id} against the golden run ${job.golden_run_id} of job ${job.name}: ${describeSeries([["angle", mine[0], "deg"], ["measured torque", mine[1], "N·m"], ["golden run's torque", gold[1], "N·m"]])}${dev}.`,
      note: "Opening and closing strokes are both drawn; the deviation compares each stroke with the golden run's stroke of the same direction." };
  }
  const prof = await api(`/profiles/${run.profile_id}`);
  const open = prof.opening || { angle_deg: [], torque_nm: [] };
  const close = prof.closing || { angle_deg: [], torque_nm: [] };
  series.unshift({ label: "reference Mref, opening", stroke: COLOURS.open, width: 2 }, { label: "reference Mref, closing", stroke: COLOURS.extra[0], width: 2 });
  data.unshift([open.angle_deg, open.torque_nm], [close.angle_deg, close.torque_nm]);
  const why = job.golden_run_id === run.id ? `Run ${run.id} is the golden run of job ${job.name}` : `Job ${job.name} has no golden run`;
  return { series, data, against: "reference",
    caption: `Run ${run.id} against the reference of profile ${prof.name} v${prof.version}: ${describeSeries([["angle", mine[0], "deg"], ["measured torque", mine[1], "N·m"], ["reference opening", open.torque_nm, "N·m"], ["reference closing", close.torque_nm, "N·m"]])}${dev}.`,
    note: `${why}: the run is drawn against the profile's reference torque Mref(angle). A technician marks a golden run on its run page.` };
}
