// Issue 7 in the browser: sequence templates and the expanded-sequence preview (job editor),
// the sizing and stability checks (job page), step-response, hysteresis-loop and endurance
// plots (run page), calibrations and their due dates (rig page).
import { api } from "./api.js";
import { h, clear, fmtNum, fmtDuration, table } from "./dom.js";
import { timePlot, xyPlot, plotFigure, describeSeries, COLOURS } from "./plots.js";
import { wordsOf, whereIn } from "./errors.js";

export const TEMPLATES = {
  step_series: { type: "step_series", positions_deg: [22.5, 45, 67.5], step_sizes_pct: [0.5, 1, 2, 5, 10], directions: ["up", "down"], settle_s: 4, reversal_s: 3 },
  ramp_loop: { type: "ramp_loop", from_deg: 20, to_deg: 70, speed_deg_s: 0.5, hold_s: 2 },
  endurance: { type: "cycles", count: 20, dwell_s: 1.5 },
  step: { type: "step", target_deg: 45, settle_s: 5, reversal_s: 3 },
};

// the editor's template buttons: each appends its step to the sequence textarea
export function templateButtons(textareaEl, onChange) {
  return h("div", { class: "actions", id: "sequence-templates" }, h("span", { class: "muted" }, "add a test type:"),
    ...Object.entries(TEMPLATES).map(([name, step]) => h("button", { type: "button", class: "secondary", dataset: { template: name }, onclick: () => {
      let seq = [];
      try { seq = JSON.parse(textareaEl.value || "[]"); } catch { seq = []; }
      if (!Array.isArray(seq)) seq = [];
      seq.push(structuredClone(step));
      textareaEl.value = JSON.stringify(seq, null, 2);
      onChange();
    } }, name.replace("_", " "))));
}

// the expanded sequence: total duration, the segments, and the setpoint against time
export function sequencePreview() {
  const el = h("div", { class: "card", id: "sequence-preview" }, h("span", { class: "muted" }, "preview: edit the sequence"));
  let plot = null;
  let timer = null;
  let token = 0;
  function update(profileId, text) {
    clearTimeout(timer);
    timer = setTimeout(async () => {
      const mine = ++token;
      let sequence;
      try { sequence = JSON.parse(text); } catch (err) { show(h("span", { class: "error" }, `sequence is not JSON: ${err.message}`)); return; }
      try {
        const p = await api("/jobs/sequence-preview", { method: "POST", body: { profile_id: profileId, sequence } });
        if (mine !== token) return;
        const f = plotFigure("Setpoint against time", "preview-plot", { level: "h2", caption: `The setpoint of the expanded sequence: ${p.n_segments} segments over ${fmtDuration(p.duration_s)}.` });
        const plotEl = f.el;
        show(h("div", {}, h("strong", { id: "preview-duration" }, `expanded: ${p.n_segments} segments, ${fmtDuration(p.duration_s)} (${fmtNum(p.duration_s, 6)} s)`),
          (p.prompts || []).length ? h("p", { id: "preview-prompts" }, `${p.prompts.length} operator prompt${p.prompts.length > 1 ? "s" : ""} (the run waits for a confirmation; no sequence time): `,
            p.prompts.map((q) => `at ${fmtNum(q.t_s)} s “${q.message}” (timeout ${fmtDuration(q.timeout_s)})`).join("; ")) : null,
          f.fig,
          h("details", {}, h("summary", {}, "segments"), table(["kind", "role", "from [s]", "to [s]", "from [deg]", "to [deg]"],
            p.segments.slice(0, 200).map((s) => h("tr", {}, h("td", {}, s.kind), h("td", {}, s.role), h("td", { class: "num" }, fmtNum(s.t0_s)), h("td", { class: "num" }, fmtNum(s.t1_s)),
              h("td", { class: "num" }, fmtNum(s.from_deg)), h("td", { class: "num" }, fmtNum(s.to_deg)))), { id: "preview-segments" }))));
        const xs = []; const ys = [];
        for (const s of p.segments) { xs.push(s.t0_s, s.t1_s); ys.push(s.from_deg, s.to_deg); }
        if (plot) plot.destroy();
        plot = timePlot(plotEl, { series: [{ label: "setpoint [deg]", stroke: COLOURS.setpoint }], yLabel: "deg", height: 180, data: [xs, ys] });
      } catch (err) {
        if (mine !== token) return;
        const where = [...new Set((err.detail || []).map((d) => {
          const [, field, ...rest] = d.loc || [];
          const where = whereIn(d.type === "extra_forbidden" ? rest.slice(0, -1) : rest);
          const at = field === "sequence" ? where : [field, where].filter(Boolean).join(", ");
          return `${at ? `${at}: ` : ""}${wordsOf(d)}`;
        }))];
        show(h("span", { class: "error", id: "preview-error" }, where.length ? where.join("; ") : err.message));
      }
    }, 250);
  }
  function show(node) { if (plot) { plot.destroy(); plot = null; } clear(el).append(node); }
  return { el, update, destroy: () => { clearTimeout(timer); if (plot) plot.destroy(); } };
}

const VERDICT_CLASS = { stable: "pass", marginal: "marginal", unstable: "fail", not_checked: "" };

// the sizing and stability checks of a job on a rig
export async function checksCard(jobId, rigName) {
  const c = await api(`/jobs/${jobId}/checks?rig=${encodeURIComponent(rigName)}`);
  const s = c.sizing; const st = c.stability;
  const sizing = h("div", { id: "sizing-check" },
    h("h3", {}, "Sizing ", h("span", { class: `verdict ${s.ok ? "pass" : "fail"}`, id: "sizing-verdict" }, s.ok ? "OK" : "UNDERSIZED")),
    h("p", { class: "muted" }, `rated ${fmtNum(s.rated_torque_nm)} N·m, maximum allowable ${fmtNum(s.max_allowable_torque_nm)} N·m, safety factor ${fmtNum(s.safety_factor)}`),
    table(["point", "torque [N·m]", "× SF [N·m]", "margin", "within rated", "within max."], s.points.map((p) => h("tr", { class: p.within_rated && p.within_max_allowable ? "" : "fail" },
      h("td", {}, p.name), h("td", { class: "num" }, fmtNum(p.torque_nm)), h("td", { class: "num" }, fmtNum(p.required_nm)), h("td", { class: "num" }, fmtNum(p.margin, 3)),
      h("td", {}, p.within_rated ? "yes" : "NO"), h("td", {}, p.within_max_allowable ? "yes" : "NO"))), { id: "sizing-points" }),
    s.reasons.length ? h("ul", { class: "error" }, s.reasons.map((r) => h("li", {}, r))) : null);
  const stability = h("div", { id: "stability-check" },
    h("h3", {}, "Stability ", h("span", { class: `verdict ${VERDICT_CLASS[st.verdict] ?? ""}`, id: "stability-verdict" }, st.verdict.toUpperCase())),
    st.verdict === "not_checked" ? h("p", { class: "muted" }, st.reason) : h("div", {},
      h("p", {}, `vector margin ${fmtNum(st.vector_margin, 3)}, tightest at ${fmtNum(st.tightest_hz, 3)} Hz (${st.where.direction} run, ${fmtNum(st.where.opening_deg, 3)} deg, ${fmtNum(st.where.pressure_bar, 3)} bar)`),
      h("p", { class: "muted" }, `small-gain ratio (physics.md sec. 5, only sufficient): ${fmtNum(st.small_gain_ratio, 3)} — ${st.small_gain_satisfied ? "satisfied" : "not satisfied"}${st.positioner_hunts ? "; the positioner alone is unstable in the linear model (it hunts)" : ""}`)));
  const r = c.reach;
  const reach = h("div", { id: "reach-check" },
    h("h3", {}, "Rig reach ", h("span", { class: `verdict ${r.ok ? "pass" : "fail"}`, id: "reach-verdict" }, r.ok ? "OK" : "CANNOT REACH")),
    h("p", { class: "muted" }, `needs ${r.pressure_needed_bar === null ? "more than any pressure" : `${fmtNum(r.pressure_needed_bar)} bar`}, the rig's limit ${fmtNum(r.pressure_limit_bar)} bar`),
    r.reasons.length ? h("ul", { class: "error" }, r.reasons.map((x) => h("li", {}, x))) : null);
  const cal = c.calibration;
  const calEl = h("p", { id: "checks-calibration" }, `rig calibration: ${cal.state}`, cal.expired ? h("strong", { class: "error" }, ` — expired: ${cal.expired_sensors.join(", ")}`) : null);
  return { checks: c, el: h("div", { class: "card", id: "checks" }, h("h2", {}, `Checks on ${c.rig}`), reach, sizing, stability, calEl) };
}

// run page: step responses (each step's position relative to its start, against time since
// the step), the hysteresis loops (position against setpoint), the endurance trend
export async function testTypePlots(runId, metrics, el) {
  const plots = [];
  const steps = metrics.steps || []; const loops = metrics.loops || []; const end = metrics.endurance || {};
  if (steps.length) {
    el.append(h("h2", {}, "Step responses"), table(["t [s]", "from", "to", "step [%]", "realised [%]", "gain", "Td [s]", "T63 [s]", "T86 [s]", "overshoot [%]", "settling [s]", "τ [s]"],
      steps.map((s) => h("tr", {}, ...[s.t_step_s, s.from_deg, s.commanded_deg, s.commanded_step_pct, s.realised_step_pct, s.travel_gain, s.dead_time_s, s.t63_s, s.t86_s, s.overshoot_pct, s.settling_time_s, s.time_constant_s]
        .map((v) => h("td", { class: "num" }, fmtNum(v, 3))))), { id: "step-table" }));
    // each step's response against time since the step, as a fraction of its commanded change
    // (1 = at the new setpoint; never a near-zero divisor: steps are 0.5 % of the run or more);
    // a step that did not move (its final position, the mean of the window's last fifth, less
    // than a quarter of the commanded change or 0.02 deg from the start) is left out and named
    const responses = [];
    const still = [];
    for (const s of steps) {
      if (responses.length >= 8) break;
      const settle = Number.isFinite(s.window_s) ? s.window_s : 5;
      const tr = await api(`/runs/${runId}/trace?channels=angle_deg&t0_s=${s.t_step_s}&t1_s=${s.t_step_s + settle}&max_points=600`);
      const t = tr.channels.time_s; const a = tr.channels.angle_deg.map((v) => (v === null ? NaN : v));
      const n = a.length;
      const tail = a.slice(Math.floor(0.8 * n)).filter(Number.isFinite);
      const a0 = a.find(Number.isFinite);
      const moved = tail.length && a0 !== undefined ? tail.reduce((x, y) => x + y, 0) / tail.length - a0 : 0;
      const wanted = (s.commanded_deg ?? 0) - (s.from_deg ?? 0);
      if (!wanted || !(Math.abs(moved) >= Math.max(0.02, 0.25 * Math.abs(wanted)))) { still.push(s); continue; }
      responses.push({ s, data: [t.map((v) => v - s.t_step_s), a.map((v) => (Number.isFinite(v) ? (v - a0) / wanted : null))] });
    }
    const label = (s) => `${fmtNum(s.commanded_step_pct, 3)} % at ${fmtNum(s.from_deg, 3)}°`;
    const caption = `${responses.length} step response(s), as fractions of the commanded step (1 = at the new setpoint): ` +
      `${responses.map(({ s }) => `${label(s)} (T86 ${fmtNum(s.t86_s, 3)} s, overshoot ${fmtNum(s.overshoot_pct, 3)} %)`).join("; ") || "none moved"}.` +
      (still.length ? ` Left out, they did not move: ${still.map(label).join(", ")}.` : "");
    const f = plotFigure("Step responses, normalised", "step-plot", { caption });
    el.append(f.fig);
    if (responses.length) {
      plots.push(xyPlot(f.el, { series: responses.map(({ s }, i) => ({ label: label(s), stroke: [COLOURS.ref, COLOURS.meas, COLOURS.angle, COLOURS.setpoint, ...COLOURS.extra][i % 8] })),
        xLabel: "time since the step [s]", yLabel: "fraction of the commanded step", height: 240, data: [null, ...responses.map((r) => r.data)] }));
    }
  }
  if (loops.length) {
    el.append(h("h2", {}, "Hysteresis loops"), table(["from [deg]", "to [deg]", "speed [deg/s]", "dead band + hysteresis [%]", "dynamic error band [%]"],
      loops.map((l) => h("tr", {}, ...[l.from_deg, l.to_deg, l.speed_deg_s, l.dead_band_hysteresis_pct, l.dynamic_error_band_pct].map((v) => h("td", { class: "num" }, fmtNum(v, 4))))), { id: "loop-table" }));
    const tr = await api(`/runs/${runId}/trace?channels=setpoint_deg,angle_deg&max_points=4000`);
    const sp = tr.channels.setpoint_deg; const an = tr.channels.angle_deg;
    const lo = Math.min(...loops.map((l) => l.from_deg)); const hi = Math.max(...loops.map((l) => l.to_deg));
    const xs = []; const ys = [];
    sp.forEach((v, i) => { if (v >= lo && v <= hi) { xs.push(v); ys.push(an[i] - v); } });
    const f = plotFigure("Position error against setpoint", "loop-plot", { caption: `Position minus setpoint over the loops' range (${fmtNum(lo, 3)} to ${fmtNum(hi, 3)} deg): ` +
      `${describeSeries([["error", ys, "deg"]])}; ${loops.map((l) => `dead band + hysteresis ${fmtNum(l.dead_band_hysteresis_pct, 3)} %, dynamic error band ${fmtNum(l.dynamic_error_band_pct, 3)} %`).join("; ")}.` });
    el.append(f.fig);
    plots.push(xyPlot(f.el, { series: [{ label: "position error against setpoint", stroke: COLOURS.meas, points: true, size: 3 }], xLabel: "setpoint [deg]", yLabel: "position - setpoint [deg]", height: 240, data: [null, [xs, ys]] }));
  }
  if (end.cycle && end.cycle.length) {
    el.append(h("h2", {}, "Endurance trend"), h("p", { id: "endurance-summary" }, `cycles completed ${end.cycles_completed}; stroke time drift ${fmtNum(end.stroke_time_drift_s, 3)} s (${fmtNum(end.stroke_time_trend_s_per_cycle, 3)} s/cycle); torque margin drift ${fmtNum(end.torque_margin_drift, 3)} (${fmtNum(end.torque_margin_trend_per_cycle, 3)}/cycle)`));
    const f = plotFigure("Stroke times and torque margin per cycle", "endurance-plot", { caption: `${end.cycle.length} cycles: ` +
      `${describeSeries([["open stroke", end.open_stroke_time_s, "s"], ["close stroke", end.close_stroke_time_s, "s"], ["torque margin", end.torque_margin_min, ""]])}.` });
    el.append(f.fig);
    plots.push(timePlot(f.el, { xLabel: "cycle", yLabel: "s / margin", height: 220,
      series: [{ label: "open stroke [s]", stroke: COLOURS.open }, { label: "close stroke [s]", stroke: COLOURS.close }, { label: "torque margin", stroke: COLOURS.angle }],
      data: [end.cycle, end.open_stroke_time_s, end.close_stroke_time_s, end.torque_margin_min] }));
  }
  return plots;
}

// rig page: calibrations in force and their due dates; an admin adds a certificate
export function calibrationCard(rig, { admin, onAdded }) {
  const cal = rig.calibration || { state: "none", sensors: [], missing_sensors: [] };
  const form = admin ? h("form", { class: "actions", dataset: { rig: rig.name }, id: `cal-form-${rig.name}` },
    h("label", {}, "sensor ", h("select", { name: "sensor" }, ["torque_transducer", "angle_encoder", "pressure_transducer_cap", "pressure_transducer_annulus", "pressure_transducer_source"].map((s) => h("option", { value: s }, s)))),
    h("label", {}, "certificate ", h("input", { name: "certificate_id", placeholder: "certificate id", required: true })),
    h("label", {}, "calibrated ", h("input", { name: "calibrated_on", type: "date", required: true })),
    h("label", {}, "due ", h("input", { name: "due_on", type: "date", required: true })),
    h("button", { type: "submit" }, "Add calibration"), h("span", { class: "error", dataset: { role: "cal-error" } })) : null;
  if (form) {
    form.addEventListener("submit", async (e) => {
      e.preventDefault();
      const err = form.querySelector("[data-role=cal-error]");
      err.textContent = "";
      try {
        await api(`/rigs/${encodeURIComponent(rig.name)}/calibrations`, { method: "POST", body: {
          sensor: form.sensor.value, certificate_id: form.certificate_id.value, calibrated_on: form.calibrated_on.value, due_on: form.due_on.value } });
        onAdded();
      } catch (ex) { err.textContent = ex.message; }
    });
  }
  return h("div", { class: "calibrations", dataset: { rig: rig.name } },
    h("div", {}, "calibration: ", h("span", { class: `verdict ${cal.state === "valid" ? "pass" : cal.state === "expired" ? "fail" : "marginal"}`, dataset: { role: "cal-state" } }, cal.state)),
    cal.sensors.length ? table(["sensor", "certificate", "calibrated", "due", "status"], cal.sensors.map((s) => h("tr", { class: s.status === "expired" ? "fail" : "" },
      h("td", {}, s.sensor), h("td", {}, s.certificate_id), h("td", {}, s.calibrated_on), h("td", {}, s.due_on), h("td", {}, s.status)))) : null,
    cal.missing_sensors.length && cal.sensors.length ? h("div", { class: "muted" }, `no record: ${cal.missing_sensors.join(", ")}`) : null,
    form);
}
