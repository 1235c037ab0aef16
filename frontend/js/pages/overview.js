// Overview for managers: pass rate and torque-tracking error over time, by device model or by
// profile, from the finished runs of the chosen period.
import { all, qs } from "../api.js";
import { h, fmtNum, table } from "../dom.js";
import { uPlot, COLOURS } from "../plots.js";
import { navigate } from "../router.js";
import { select, field } from "../ui.js";

const PALETTE = [COLOURS.ref, COLOURS.meas, COLOURS.angle, COLOURS.setpoint, COLOURS.pressure, COLOURS.pressureRef, ...COLOURS.extra];
const DAY = 86400;

export async function overviewPage(ctx) {
  const by = ctx.query.get("by") === "profile" ? "profile" : "device";
  const days = Number(ctx.query.get("days")) || 90;
  const since = new Date(Date.now() - days * DAY * 1000).toISOString();
  const [runs, devices, profiles] = await Promise.all([all("/runs", { status: "finished", since, sort: "queued_at" }),
    all("/devices", { include_retired: true }), all("/profiles", { include_retired: true })]);
  if (!ctx.alive()) return;
  const model = Object.fromEntries(devices.map((d) => [d.id, d.model]));
  const pname = Object.fromEntries(profiles.map((p) => [p.id, p.name]));
  const groupOf = (r) => (by === "device" ? model[r.device_id] ?? `device ${r.device_id}` : pname[r.profile_id] ?? `profile ${r.profile_id}`);
  const controls = h("form", { class: "filters card", id: "overview-controls" },
    field("Group by", select("by", [["device", "device model"], ["profile", "profile"]], by)),
    field("Period", select("days", [[7, "7 days"], [30, "30 days"], [90, "90 days"], [365, "1 year"]], days)));
  controls.addEventListener("change", () => navigate(`/overview${qs({ by: controls.by.value, days: controls.days.value })}`));
  ctx.main.append(h("h1", {}, "Overview"), controls);
  if (!runs.length) { ctx.main.append(h("p", { class: "muted", id: "overview-empty" }, "No finished runs in this period.")); return; }

  const groups = [...new Set(runs.map(groupOf))].sort();
  const dayOf = (r) => Math.floor(new Date(r.finished_at || r.queued_at).getTime() / 1000 / DAY) * DAY;
  const daysX = [...new Set(runs.map(dayOf))].sort((a, b) => a - b);
  const cell = () => daysX.map(() => ({ n: 0, pass: 0, judged: 0, err: [] }));
  const acc = Object.fromEntries(groups.map((g) => [g, cell()]));
  const totals = Object.fromEntries(groups.map((g) => [g, { n: 0, pass: 0, marginal: 0, fail: 0, err: [] }]));
  for (const r of runs) {
    const g = groupOf(r); const i = daysX.indexOf(dayOf(r)); const c = acc[g][i]; const t = totals[g];
    c.n++; t.n++;
    if (r.verdict) { c.judged++; if (r.verdict === "pass") c.pass++; t[r.verdict]++; }
    const e = r.metrics?.torque_rms_error_pct;
    if (typeof e === "number") { c.err.push(e); t.err.push(e); }
  }
  const mean = (a) => (a.length ? a.reduce((x, y) => x + y, 0) / a.length : null);
  const passData = [daysX, ...groups.map((g) => acc[g].map((c) => (c.judged ? (100 * c.pass) / c.judged : null)))];
  const errData = [daysX, ...groups.map((g) => acc[g].map((c) => mean(c.err)))];
  const plots = h("div", { class: "plots" });
  ctx.main.append(plots);
  const mk = (title, id, data, yLabel) => {
    const el = h("div", {}); plots.append(h("div", { class: "plot", id }, h("h3", {}, title), el));
    const u = new uPlot({ width: Math.max(300, el.clientWidth - 4), height: 260, scales: { x: { time: true } },
      series: [{}, ...groups.map((g, i) => ({ label: g, stroke: PALETTE[i % PALETTE.length], width: 2, spanGaps: true, points: { show: true, size: 6 } }))],
      axes: [{}, { label: yLabel, size: 55 }] }, data, el);
    const ro = new ResizeObserver(() => u.setSize({ width: Math.max(300, el.clientWidth - 4), height: 260 })); ro.observe(el);
    ctx.onCleanup(() => { ro.disconnect(); u.destroy(); });
  };
  mk("Pass rate per day [%]", "plot-pass-rate", passData, "pass rate [%]");
  mk("Torque-tracking error (RMS, mean per day) [% of max]", "plot-rms-error", errData, "RMS error [%]");
  ctx.main.append(h("h2", {}, by === "device" ? "By device model" : "By profile"),
    table([by === "device" ? "device model" : "profile", "runs", "pass", "marginal", "fail", "pass rate", "mean RMS error [%]", "worst RMS error [%]"],
      groups.map((g) => { const t = totals[g]; const judged = t.pass + t.marginal + t.fail;
        return h("tr", {}, h("td", {}, g), h("td", { class: "num" }, t.n), h("td", { class: "num" }, t.pass), h("td", { class: "num" }, t.marginal), h("td", { class: "num" }, t.fail),
          h("td", { class: "num" }, judged ? `${fmtNum((100 * t.pass) / judged, 3)} %` : "–"), h("td", { class: "num" }, fmtNum(mean(t.err), 3)),
          h("td", { class: "num" }, t.err.length ? fmtNum(Math.max(...t.err), 3) : "–")); }), { id: "overview-table" }));
}
