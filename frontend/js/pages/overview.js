// Overview for managers: runs, pass rate and torque-tracking error per day, week or month, by
// device model, profile, job, rig, operator or serial, from GET /stats/runs (aggregated in
// the database: a lab's year is one request, not its runs). The time axis spans the period
// chosen, the pass rate 0-100 %; the table below is the plots' text alternative.
import { api, qs } from "../api.js";
import { h, put, fmtNum, fmtTime, table } from "../dom.js";
import { uPlot, COLOURS } from "../plots.js";
import { navigate } from "../router.js";
import { select, field } from "../ui.js";
import { timeZone, fmtDate } from "../time.js";

const PALETTE = [COLOURS.ref, COLOURS.meas, COLOURS.angle, COLOURS.setpoint, COLOURS.pressure, COLOURS.pressureRef, ...COLOURS.extra];
const GROUPS = [["device_model", "device model"], ["profile", "profile"], ["job", "job"], ["rig", "rig"], ["operator", "operator"], ["serial", "device serial"]];
const PERIODS = [[7, "7 days", "day"], [30, "30 days", "day"], [90, "90 days", "week"], [365, "1 year", "month"]];
const MAX_SERIES = 8;
const DAY_MS = 86400e3;

const pct = (x) => (x === null || x === undefined ? "–" : `${fmtNum(100 * x, 3)} %`);
const num = (x) => (x === null || x === undefined ? "–" : fmtNum(x, 3));

function groupLabel(item, by) {
  if (item.group !== null && item.group !== undefined) return by === "job" && item.group_id ? `${item.group} (job ${item.group_id})` : String(item.group);
  return by === "operator" ? "(no operator)" : "all runs";
}

export async function overviewPage(ctx) {
  const legacy = { device: "device_model" };
  const byParam = ctx.query.get("by");
  const by = GROUPS.some(([g]) => g === byParam) ? byParam : legacy[byParam] || "device_model";
  const days = PERIODS.some(([d]) => String(d) === ctx.query.get("days")) ? Number(ctx.query.get("days")) : 90;
  const bucketDefault = PERIODS.find(([d]) => d === days)[2];
  const bucket = ["day", "week", "month"].includes(ctx.query.get("per")) ? ctx.query.get("per") : bucketDefault;
  const zone = timeZone();
  const untilMs = Date.now();
  const sinceMs = untilMs - days * DAY_MS;
  const period = { since: new Date(sinceMs).toISOString(), until: new Date(untilMs).toISOString(), tz: zone };
  const controls = h("form", { class: "filters card", id: "overview-controls", "aria-label": "What the overview shows" },
    field("Group by", select("by", GROUPS, by)),
    field("Period", select("days", PERIODS.map(([d, label]) => [d, label]), days)),
    field("Per", select("per", [["day", "day"], ["week", "week"], ["month", "month"]], bucket)));
  controls.addEventListener("change", (e) => {
    const per = e.target.name === "days" ? "" : controls.per.value;
    navigate(`/overview${qs({ by: controls.by.value, days: controls.days.value, per: per === bucketDefault ? "" : per })}`);
  });
  put(ctx.main, h("h1", {}, "Overview"), controls);
  const [series, totals] = await Promise.all([
    api(`/stats/runs${qs({ ...period, group_by: by, bucket })}`), api(`/stats/runs${qs({ ...period, group_by: by })}`)]);
  if (!ctx.alive()) return;
  const csv = `/api/v1/stats/runs.csv${qs({ ...period, group_by: by, bucket })}`;
  put(ctx.main, h("p", { class: "muted", id: "overview-period" },
    `${fmtTime(period.since)} to ${fmtTime(period.until)}, per ${bucket} (${zone}). `,
    "Every run counts in “runs”, whatever its status. The pass rate is of the judged runs (finished, with criteria): an aborted or cancelled run is counted but not judged, and its RMS error is not used."));
  if (!totals.items.length) {
    put(ctx.main, h("div", { class: "card empty", id: "overview-empty" }, h("p", {}, "No runs in this period."),
      h("p", {}, "Choose a longer period, or start a run from a ", h("a", { href: "/jobs" }, "job"), ".")));
    return;
  }
  const groups = totals.items.map((t) => ({ key: `${t.group}\u0000${t.group_id}`, label: groupLabel(t, by), total: t }));
  const shown = [...groups].sort((a, b) => b.total.runs - a.total.runs).slice(0, MAX_SERIES);
  const starts = [...new Set(series.items.map((i) => Date.parse(i.bucket_start) / 1000))].sort((a, b) => a - b);
  const cell = new Map(series.items.map((i) => [`${i.group}\u0000${i.group_id}\u0000${Date.parse(i.bucket_start) / 1000}`, i]));
  const column = (g, f) => starts.map((s) => { const i = cell.get(`${g.key}\u0000${s}`); return i ? f(i) : null; });
  const plots = h("div", { class: "plots" });
  put(ctx.main, h("div", { class: "actions" }, h("a", { class: "button secondary", id: "export-stats-csv", href: csv, download: "" }, "Export statistics (CSV)")), plots);
  const tzDate = (ts) => uPlot.tzDate(new Date(ts * 1000), zone);
  const mk = (title, id, data, yLabel, yRange, caption) => {
    const el = h("div", { class: "plot-canvas", "aria-hidden": "true" });
    const capId = `${id}-caption`;
    plots.append(h("figure", { class: "plot", id, "aria-labelledby": `${id}-title`, "aria-describedby": capId },
      h("h2", { id: `${id}-title`, class: "plot-title" }, title), el, h("figcaption", { class: "plot-summary", id: capId }, caption)));
    const width = () => Math.max(300, el.clientWidth - 4);
    const u = new uPlot({ width: width(), height: 260, tzDate,
      scales: { x: { time: true, range: [sinceMs / 1000, untilMs / 1000] }, y: yRange ? { range: yRange } : { range: (u, lo, hi) => [0, Math.max(1, hi * 1.1)] } },
      series: [{ label: "bucket", value: (u, v) => (v == null ? "–" : fmtDate(v * 1000, zone)) },
        ...shown.map((g, i) => ({ label: g.label, stroke: PALETTE[i % PALETTE.length], width: 2, spanGaps: true, points: { show: true, size: 6 } }))],
      axes: [{}, { label: yLabel, size: 55 }],
      // the axes' ranges as drawn, for whoever checks them (the tests)
      hooks: { draw: [(p) => Object.assign(el.dataset, { xMin: p.scales.x.min, xMax: p.scales.x.max, yMin: p.scales.y.min, yMax: p.scales.y.max })] } }, data, el);
    const ro = new ResizeObserver(() => u.setSize({ width: width(), height: 260 })); ro.observe(el);
    ctx.onCleanup(() => { ro.disconnect(); u.destroy(); });
  };
  const more = groups.length > shown.length ? ` (the ${shown.length} groups with the most runs are plotted; the table has all ${groups.length})` : "";
  mk(`Pass rate per ${bucket} [%]`, "plot-pass-rate", [starts, ...shown.map((g) => column(g, (i) => (i.pass_rate === null ? null : 100 * i.pass_rate)))],
    "pass rate [%]", [0, 100], `Pass rate of the judged runs per ${bucket}: ${shown.map((g) => `${g.label} ${pct(g.total.pass_rate)} over the period`).join("; ")}${more}.`);
  mk(`Torque-tracking error (RMS, mean per ${bucket}) [% of max]`, "plot-rms-error", [starts, ...shown.map((g) => column(g, (i) => i.rms_error_mean_pct))],
    "RMS error [%]", null, `Mean RMS error of the finished runs per ${bucket}: ${shown.map((g) => `${g.label} ${num(g.total.rms_error_mean_pct)} % (p95 ${num(g.total.rms_error_p95_pct)} %)`).join("; ")}${more}.`);
  mk(`Runs per ${bucket}`, "plot-runs", [starts, ...shown.map((g) => column(g, (i) => i.runs))], "runs", null,
    `Runs per ${bucket}, every status: ${shown.map((g) => `${g.label} ${g.total.runs} (${g.total.by_status.aborted} aborted)`).join("; ")}${more}.`);
  const heading = GROUPS.find(([g]) => g === by)[1];
  put(ctx.main, h("h2", {}, `By ${heading}, over the period`),
    table([heading, "runs", "finished", "aborted", "cancelled", "pass", "marginal", "fail", "pass rate", "mean RMS error [%]", "p95 RMS error [%]", "max RMS error [%]"]
      .map((x, i) => h("th", { scope: "col", class: i ? "num" : "" }, x)),
    groups.map(({ label, total: t }) => h("tr", {}, h("th", { scope: "row" }, label),
      ...[t.runs, t.by_status.finished, t.by_status.aborted, t.by_status.cancelled, t.by_verdict.pass, t.by_verdict.marginal, t.by_verdict.fail].map((v) => h("td", { class: "num" }, v)),
      h("td", { class: "num" }, pct(t.pass_rate)), h("td", { class: "num" }, num(t.rms_error_mean_pct)), h("td", { class: "num" }, num(t.rms_error_p95_pct)),
      h("td", { class: "num" }, num(t.rms_error_max_pct)))), { id: "overview-table" }));
}
