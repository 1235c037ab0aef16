// The live view of a running run: the SSE stream (/runs/{id}/events, cookie auth, resumes with
// Last-Event-ID), a bounded min/max buffer, and plots redrawn at 20-33 frames/s from a short
// playback queue (the trace arrives in chunks of about 0.1 s; releasing each over two frames
// keeps the picture moving smoothly at the cost of one frame of extra delay).
import { api } from "./api.js";
import { h, put, clear, badge, fmtDuration, fmtTime } from "./dom.js";
import { timePlot, xyPlot, plotFigure, describeSeries, LiveBuffer, COLOURS } from "./plots.js";
import { can, banner, confirmDialog } from "./ui.js";
import { stepDurations, stepLabel } from "./sequence.js";
import { abortReason } from "./errors.js";

const FRAME_MS = 30; // 33 frames/s at most: 20 or more on a busy machine
const LAG_S = 0.1;
const TERMINAL = new Set(["finished", "aborted", "cancelled"]);

export const liveStats = { draws: 0, samples: 0, points: 0, events: 0, frames: [] };
window.__valverigLive = liveStats;

export function liveRun(container, run, { onEnd, onStatus, height = 220 } = {}) {
  const statusEl = h("span", { id: "live-status" }, badge(run.status));
  const elapsedEl = h("span", { id: "live-elapsed" }, "–");
  const remainingEl = h("span", { id: "live-remaining" }, "–");
  const bar = h("div", {});
  const steps = run.snapshot?.sequence?.steps || [];
  const durations = stepDurations(steps, run.snapshot?.profile?.run_deg || 90, run.expected_duration_s);
  const stepEls = steps.map((s) => h("span", {}, stepLabel(s)));
  const cancelBtn = can("technician") ? h("button", { class: "danger", id: "cancel-run", onclick: cancel }, "Cancel run") : null;
  const endEl = h("div", { id: "live-end", role: "status" });
  const promptEl = h("div", { id: "prompt-slot" });
  const plotsEl = h("div", { class: "plots" });
  const waiting = h("p", { class: "muted", id: "live-waiting" }, run.status === "queued" ? "Queued: waiting for the rig…" : "Waiting for data…");
  put(clear(container),
    h("div", { class: "card" },
      h("div", { class: "actions" }, h("strong", {}, `Run ${run.id}`), statusEl,
        h("span", {}, "elapsed ", elapsedEl), h("span", {}, "remaining ", remainingEl), cancelBtn),
      h("div", { class: "progress", id: "live-progress", role: "progressbar", "aria-label": "progress of the run", "aria-valuemin": "0", "aria-valuemax": "100", "aria-valuenow": "0" }, bar),
      h("div", { class: "steps", id: "live-steps" }, stepEls), endEl), promptEl,
    waiting, plotsEl);

  let buffer = null; let plots = []; let names = []; const captions = []; let captionAt = 0;
  const queue = []; let latest = null; let playhead = null; let lastTick = performance.now();
  let ended = false;

  async function cancel() {
    cancelBtn.disabled = true;
    const sure = await confirmDialog({ title: `Cancel run ${run.id}?`, danger: true, confirm: "Cancel the run", cancel: "Keep running",
      body: [h("p", {}, "The rig goes to its safe state at once (relief valve open, both chambers to tank) and then depressurises."),
        h("p", {}, "The run ends as cancelled: it keeps what was measured so far, but is not judged.")] });
    if (!sure || ended) { if (!ended) cancelBtn.disabled = false; return; }
    try { await api(`/runs/${run.id}/cancel`, { method: "POST", body: {} }); banner("Cancel requested: the rig goes to its safe state.", "info"); } catch (err) { banner(err.message); cancelBtn.disabled = false; }
  }

  // the operator prompt the run waits at (status waiting_for_operator): its message and, for
  // a technician, the Confirm button (POST /runs/{id}/confirm with the step, so that a second
  // click never confirms the next prompt unread); focus goes to it when it appears
  let shownPrompt = null; let promptStep = null;
  function showPrompt(s) {
    const p = s.status === "waiting_for_operator" && !TERMINAL.has(s.status) ? s.prompt : null;
    const key = p ? `${p.step}|${p.since}` : null;
    if (key === shownPrompt) return;
    shownPrompt = key; promptStep = p ? p.step : null;
    clear(promptEl);
    if (!p) return;
    markSteps();
    const deadline = p.since ? new Date(new Date(p.since).getTime() + 1000 * p.timeout_s) : null;
    const btn = can("technician") ? h("button", { type: "button", id: "prompt-confirm" }, "Confirm") : null;
    if (btn) {
      btn.addEventListener("click", async () => {
        btn.disabled = true;
        try { await api(`/runs/${run.id}/confirm`, { method: "POST", body: { step: p.step } }); banner("Confirmed: the run goes on.", "info"); } catch (err) { banner(err.message); btn.disabled = false; }
      });
    }
    promptEl.append(h("div", { class: "card prompt", id: "prompt", role: "alertdialog", "aria-labelledby": "prompt-title", "aria-describedby": "prompt-message" },
      h("h2", { id: "prompt-title" }, `The run waits for the operator (step ${p.step + 1})`),
      h("p", { id: "prompt-message", class: "prompt-message" }, p.message),
      h("p", { class: "muted" }, "The rig is in its safe hold: relief valve open, both chambers to tank, the positioner holding its position.",
        deadline ? ` Without a confirmation by ${fmtTime(deadline.toISOString())} the run is aborted.` : ""),
      h("div", { class: "actions" }, btn || h("span", { class: "muted", id: "prompt-who" }, "A technician confirms this prompt."), cancelBtn ? h("span", { class: "muted" }, "Cancel run stops it instead.") : null)));
    if (btn) btn.focus();
  }

  function setupPlots(channels, units) {
    names = ["time_s", ...["torque_ref_nm", "torque_nm", "angle_deg", "setpoint_deg", "pressure_bar", "pressure_ref_bar"].filter((c) => channels.includes(c))];
    buffer = new LiveBuffer(names, 8192);
    waiting.remove();
    const mk = (title, id) => { const f = plotFigure(title, id, { caption: "Waiting for data." }); plotsEl.append(f.fig); captions.push(f.caption); return f.el; };
    const has = (c) => names.includes(c);
    const torque = [has("torque_ref_nm") && ["torque_ref_nm", "reference Mref", COLOURS.ref, 2], has("torque_nm") && ["torque_nm", "measured M", COLOURS.meas, 1]].filter(Boolean);
    plots.push({ kind: "t", chans: torque.map((s) => s[0]), u: timePlot(mk("Torque against time", "live-torque-time"), { height, yLabel: `torque [${units.torque_nm || "N·m"}]`, sync: `live${run.id}`, series: torque.map(([, label, stroke, width]) => ({ label, stroke, width })) }) });
    plots.push({ kind: "xy", chans: torque.map((s) => s[0]), u: xyPlot(mk("Torque against valve angle", "live-torque-angle"), { height, xLabel: "valve angle [deg]", yLabel: "torque [N·m]", series: torque.map(([, label, stroke, width]) => ({ label, stroke, width })) }) });
    const ang = [has("angle_deg") && ["angle_deg", "angle", COLOURS.angle], has("setpoint_deg") && ["setpoint_deg", "setpoint", COLOURS.setpoint]].filter(Boolean);
    plots.push({ kind: "t", chans: ang.map((s) => s[0]), u: timePlot(mk("Angle and setpoint", "live-angle"), { height, yLabel: "angle [deg]", sync: `live${run.id}`, series: ang.map(([, label, stroke]) => ({ label, stroke })) }) });
    const pr = [has("pressure_bar") && ["pressure_bar", "pressure", COLOURS.pressure], has("pressure_ref_bar") && ["pressure_ref_bar", "pressure reference", COLOURS.pressureRef]].filter(Boolean);
    if (pr.length) plots.push({ kind: "t", chans: pr.map((s) => s[0]), u: timePlot(mk("Pressure and pressure reference", "live-pressure"), { height, yLabel: "pressure [bar]", sync: `live${run.id}`, series: pr.map(([, label, stroke]) => ({ label, stroke })) }) });
  }

  function draw() {
    const t = buffer.view("time_s");
    for (const p of plots) {
      if (p.kind === "t") p.u.setData([t, ...p.chans.map((c) => buffer.view(c))]);
      else p.u.setData([null, ...p.chans.map((c) => [buffer.view("angle_deg"), buffer.view(c)])]);
    }
    liveStats.draws++; liveStats.points = buffer.len; liveStats.samples = buffer.samples;
    liveStats.frames.push(performance.now()); if (liveStats.frames.length > 200) liveStats.frames.splice(0, 100);
    const elapsed = buffer.lastTime ?? 0;
    elapsedEl.textContent = fmtDuration(elapsed);
    if (!ended) remainingEl.textContent = fmtDuration(Math.max(0, run.expected_duration_s - elapsed));
    const done = Math.min(100, (100 * elapsed) / run.expected_duration_s);
    bar.style.width = `${done.toFixed(1)}%`;
    bar.parentElement.setAttribute("aria-valuenow", done.toFixed(0));
    const now = performance.now();
    if (now - captionAt > 1000 || ended) {
      // the plots' text alternative, at most once a second
      captionAt = now;
      plots.forEach((p, i) => {
        const vals = p.chans.map((c) => [c.replace(/_nm$|_deg$|_bar$/, ""), buffer.view(c), c.endsWith("_nm") ? "N·m" : c.endsWith("_deg") ? "deg" : "bar"]);
        captions[i].textContent = `${fmtDuration(elapsed)} of data: ${describeSeries(vals)}.`;
      });
    }
    markSteps(elapsed);
  }

  // the steps done and the current one: by the elapsed sequence time, or, while the run waits
  // at a prompt (which takes no time, so the samples cannot say), the prompt's step
  function markSteps(elapsed = buffer?.lastTime ?? 0) {
    if (promptStep !== null) {
      stepEls.forEach((el, i) => { el.className = i < promptStep ? "done" : i === promptStep ? "current" : ""; });
      return;
    }
    let acc = 0;
    durations.forEach((d, i) => { stepEls[i].className = elapsed >= acc + d ? "done" : elapsed >= acc ? "current" : ""; acc += d; });
  }

  // release queued samples up to the playhead, one frame at a time
  function tick() {
    const now = performance.now();
    const dt = (now - lastTick) / 1000; lastTick = now;
    if (!buffer || !queue.length || latest === null) return;
    playhead = playhead === null ? latest - LAG_S : playhead + dt;
    if (playhead < latest - LAG_S - 0.5 || ended) playhead = ended ? Infinity : latest - LAG_S; // fell behind (lockstep runs): catch up
    if (playhead > latest) playhead = latest;
    let released = false;
    while (queue.length) {
      const c = queue[0]; const t = c.time_s; let k = 0;
      while (k < t.length && t[k] <= playhead) k++;
      if (!k) break;
      if (k === t.length) { buffer.push(c); queue.shift(); } else {
        buffer.push(Object.fromEntries(Object.entries(c).map(([n, v]) => [n, v.slice(0, k)])));
        queue[0] = Object.fromEntries(Object.entries(c).map(([n, v]) => [n, v.slice(k)]));
      }
      released = true;
    }
    if (released) draw();
  }
  const timer = setInterval(tick, FRAME_MS);

  const es = new EventSource(`/api/v1/runs/${run.id}/events`);
  es.addEventListener("status", (e) => {
    const s = JSON.parse(e.data);
    if (onStatus) onStatus(s);
    clear(statusEl).append(badge(s.cancel_requested && !TERMINAL.has(s.status) ? "cancelling" : s.status, s.status));
    showPrompt(s);
    if (s.status === "running" && waiting.isConnected) waiting.textContent = "Running: waiting for data…";
    if (TERMINAL.has(s.status)) {
      ended = true; es.close();
      // the run is over: no time remains, whatever the estimate said
      remainingEl.textContent = "–";
      const why = s.abort_reason ? abortReason(s.abort_reason) : null;
      clear(endEl).append(h("p", { class: s.status === "finished" ? "" : "error" }, `Run ${run.id} ${s.status}`,
        s.verdict ? `: ${s.verdict.toUpperCase()}` : "", why ? ` — ${why.plain}` : "", why && why.next ? ` ${why.next}` : ""));
      if (buffer) { tick(); while (queue.length) { buffer.push(queue.shift()); } draw(); }
      if (cancelBtn) cancelBtn.remove();
      const dlg = document.getElementById("confirm-dialog");
      if (dlg) dlg.querySelector("#confirm-cancel").click();
      if (onEnd) onEnd(s);
    }
  });
  es.addEventListener("channels", (e) => { if (!buffer) { const d = JSON.parse(e.data); setupPlots(d.channels, d.units); } });
  es.addEventListener("samples", (e) => {
    const d = JSON.parse(e.data);
    liveStats.events++;
    if (!buffer) return;
    const c = {}; for (const n of names) c[n] = d.channels[n] || [];
    if (!c.time_s.length) return;
    queue.push(c); latest = c.time_s[c.time_s.length - 1];
  });
  es.onerror = () => { if (!ended && es.readyState === EventSource.CLOSED) banner("The live connection was lost; reload the page to reconnect."); };

  return () => { ended = true; es.close(); clearInterval(timer); for (const p of plots) p.u.destroy(); plots = []; };
}
