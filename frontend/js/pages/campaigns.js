// Robustness campaigns (physics.md sec. 8.6): the list, a new campaign, and one campaign with
// Tables IV and V in the paper's layout (our verdict beside the paper's, colour-coded), the
// degradation distributions as box plots, the nominal traces, live progress (SSE) and the PDF.
import { api, all } from "../api.js";
import { h, put, append, fmtTime, fmtDuration, fmtNum, table, dl, badge } from "../dom.js";
import { navigate } from "../router.js";
import { can, banner, field, input, select, showFieldErrors, clearFieldErrors } from "../ui.js";
import { timePlot, plotFigure, describeSeries, COLOURS } from "../plots.js";

const LABEL = { flow_control: "A: flow controller", pressure_limitation: "B: pressure limitation" };
const SHORT = { flow_control: "A", pressure_limitation: "B" };
const BANDS = { robust: "robust", less_sensitive: "less sensitive", sensitive: "sensitive", very_sensitive: "very sensitive" };
const TITLES = { IV: "Table IV: variations of the tested positioner", V: "Table V: variations of the rig" };
const BUILTINS = [["paper-nominal", "paper-nominal (built-in, 5000 N·m)"], ["table1-min", "Table I min scaling (1000 N·m)"], ["table1-nominal", "Table I nominal scaling (5000 N·m)"]];

function verdictCell(v, extra) {
  return h("td", { class: `band ${v ? `band-${v}` : "band-pending"}` }, v ? BANDS[v] || v : "pending", extra ? h("div", { class: "muted" }, extra) : null);
}

function pct(v) { return v === null || v === undefined ? "–" : `${v >= 0 ? "+" : ""}${v.toFixed(0)} %`; }

const RELOAD_MS = 5000;

const ACTIVE = new Set(["queued", "running"]);

// the progress of a campaign in simulations (each unit is one simulated run of the model,
// not a run on a rig); the ETA counts down between the server's updates and is gone once the
// campaign is over
function progressBar(p) {
  const active = ACTIVE.has(p.status ?? "running");
  const eta = h("span", { class: "eta", dataset: { role: "eta" } });
  const el = h("div", { class: "progress", id: "campaign-progress", role: "progressbar", "aria-label": "simulations done",
    "aria-valuemin": "0", "aria-valuemax": String(p.units_total), "aria-valuenow": String(p.units_done) },
  h("div", { class: "progress-bar", style: `width:${(100 * (p.fraction || 0)).toFixed(1)}%` }),
  h("span", { class: "progress-text" }, `${p.units_done} / ${p.units_total} simulations`, eta));
  const at = performance.now();
  el.tick = () => {
    if (!active || p.eta_s === null || p.eta_s === undefined) { eta.textContent = ""; return; }
    const left = p.eta_s - (performance.now() - at) / 1000;
    eta.textContent = left > 0.5 ? ` · about ${fmtDuration(left)} left` : " · finishing…";
  };
  el.tick();
  return el;
}

export async function campaignsPage(ctx) {
  const [page, profiles, devices] = await Promise.all([api("/campaigns?limit=100"), all("/profiles", { latest: true }), all("/devices")]);
  if (!ctx.alive()) return;
  const rows = page.items.map((c) => h("tr", {},
    h("td", {}, h("a", { href: `/campaigns/${c.id}` }, c.name)), h("td", {}, badge(c.status, c.status)),
    h("td", { class: "num" }, `${c.progress.units_done} / ${c.progress.units_total}`), h("td", {}, c.strategies.map((s) => SHORT[s]).join(", ")),
    h("td", {}, String(c.samples_per_row)), h("td", {}, fmtTime(c.created_at))));
  put(ctx.main, h("h1", {}, "Robustness campaigns"),
    h("p", { class: "muted" }, "The paper's Monte Carlo study (Tables IV and V) for a profile and a device, run by the compute workers as simulations of the model (no rig is used)."),
    can("technician") ? newForm(profiles, devices) : null,
    page.items.length
      ? table(["name", "status", "simulations", "strategies", "samples / row", "created"], rows, { id: "campaigns" })
      : h("div", { class: "card empty", id: "campaigns-empty" }, h("p", {}, "No campaign yet."),
        h("p", {}, can("technician") ? "Start one with the form above, or with “Check robustness first” on a job." : "A technician starts campaigns from a job or from this page.")));
}

function newForm(profiles, devices) {
  const profileOpts = [...BUILTINS, ...profiles.map((p) => [`id:${p.id}`, `${p.name} v${p.version}`])];
  const form = h("form", { class: "grid card", id: "campaign-form" },
    field("Name", input("name", "", { placeholder: "robustness of …" })),
    field("Profile", select("profile", profileOpts, "paper-nominal")),
    field("Device (its simulation parameters)", select("device_id", [["", "default actuator, sized to the profile"], ...devices.map((d) => [d.id, `${d.serial} (${d.model})`])], "")),
    field("Samples per row and strategy", input("samples_per_row", "20", { type: "number", min: 0, max: 10000 }), "simulations per table row"),
    field("Seed", input("seed", "1", { type: "number", min: 0 })),
    field("Strategies", h("span", {}, ...["flow_control", "pressure_limitation"].map((s) => h("label", { class: "inline" },
      h("input", { type: "checkbox", name: "strategies", value: s, checked: true }), ` ${LABEL[s]} `)))),
    h("div", { class: "wide actions" }, h("button", { type: "submit", id: "campaign-start" }, "Start campaign")));
  form.addEventListener("submit", async (e) => {
    e.preventDefault(); clearFieldErrors(form);
    const prof = form.profile.value;
    const body = { samples_per_row: Number(form.samples_per_row.value), seed: Number(form.seed.value),
      strategies: [...form.querySelectorAll("input[name=strategies]:checked")].map((x) => x.value) };
    if (form.name.value.trim()) body.name = form.name.value.trim();
    if (prof.startsWith("id:")) body.profile_id = Number(prof.slice(3)); else body.builtin_profile = prof;
    if (form.device_id.value) body.device_id = Number(form.device_id.value);
    try {
      const c = await api("/campaigns", { method: "POST", body });
      navigate(`/campaigns/${c.id}`);
    } catch (err) { if (err.status === 422) showFieldErrors(form, err); else banner(err.message); }
  });
  return form;
}

// one horizontal box plot per row and strategy: whiskers min-max, box q1-q3, median, p95 dot
function boxPlots(rows, strategies, tableName) {
  const items = [];
  for (const r of rows) if (r.table === tableName) for (const s of strategies) if (r[s]?.box_degradation_pct?.median !== null && r[s]?.box_degradation_pct?.median !== undefined) items.push([r, s]);
  if (!items.length) return h("p", { class: "muted" }, "No samples yet.");
  const NS = "http://www.w3.org/2000/svg";
  const svg = (tag, attrs = {}, ...kids) => { const el = document.createElementNS(NS, tag); for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, String(v)); kids.forEach((k) => el.append(k)); return el; };
  const W = 760, left = 230, right = 20, rowH = 22, top = 10, H = top + rowH * items.length + 34;
  let lo = 0, hi = 0;
  for (const [r, s] of items) { const b = r[s].box_degradation_pct; lo = Math.min(lo, b.min); hi = Math.max(hi, b.max); }
  if (hi - lo < 1) hi = lo + 1;
  const x = (v) => left + (W - left - right) * (v - lo) / (hi - lo);
  const root = svg("svg", { viewBox: `0 0 ${W} ${H}`, width: "100%", class: "boxplot", "data-table": tableName, role: "img" });
  root.append(svg("title", {}, document.createTextNode(`degradation distributions, ${TITLES[tableName]}`)));
  items.forEach(([r, s], i) => {
    const b = r[s].box_degradation_pct, y = top + i * rowH + rowH / 2;
    const col = s === "flow_control" ? COLOURS.open : COLOURS.close;
    const g = svg("g", { class: "box", "data-row": r.key, "data-strategy": s });
    g.append(svg("text", { x: left - 6, y: y + 4, "text-anchor": "end", "font-size": 11 }, document.createTextNode(`${r.parameter} · ${SHORT[s]}`)),
      svg("line", { x1: x(b.min), x2: x(b.max), y1: y, y2: y, stroke: col }),
      svg("rect", { x: x(b.q1), y: y - 7, width: Math.max(1, x(b.q3) - x(b.q1)), height: 14, fill: "#fff", stroke: col }),
      svg("line", { x1: x(b.median), x2: x(b.median), y1: y - 7, y2: y + 7, stroke: col, "stroke-width": 2 }),
      svg("circle", { cx: x(b.p95), cy: y, r: 2.5, fill: "#000" }));
    root.append(g);
  });
  const yAxis = top + rowH * items.length + 4;
  root.append(svg("line", { x1: left, x2: W - right, y1: yAxis, y2: yAxis, stroke: "#999" }));
  for (let k = 0; k <= 4; k++) {
    const v = lo + (hi - lo) * k / 4;
    root.append(svg("text", { x: x(v), y: yAxis + 14, "text-anchor": "middle", "font-size": 10 }, document.createTextNode(`${v.toFixed(0)} %`)));
  }
  root.append(svg("text", { x: (left + W) / 2, y: yAxis + 28, "text-anchor": "middle", "font-size": 10 }, document.createTextNode("degradation of e_rms against nominal (dot: p95)")));
  if (lo < 0) root.append(svg("line", { x1: x(0), x2: x(0), y1: top, y2: yAxis, stroke: "#bbb", "stroke-dasharray": "3 3" }));
  return root;
}

function paperTable(c, tableName) {
  const rows = (c.results.rows || []).filter((r) => r.table === tableName);
  if (!rows.length) return null;
  const heads = [h("th", { rowspan: 2 }, "parameter"), h("th", { rowspan: 2 }, "perturbation")];
  const sub = [];
  for (const s of c.strategies) { heads.push(h("th", { colspan: 4 }, LABEL[s])); sub.push(h("th", {}, "verdict"), h("th", {}, "paper"), h("th", {}, "worst extreme"), h("th", {}, "samples: median / p95 / worst")); }
  const body = rows.map((r) => h("tr", { dataset: { row: r.key } }, h("td", {}, r.parameter), h("td", {}, r.perturbation),
    ...c.strategies.flatMap((s) => {
      const e = r[s] || {};
      return [verdictCell(e.verdict), verdictCell(e.paper_verdict), h("td", {}, pct(e.degradation_pct)),
        h("td", {}, `${pct(e.degradation_median_pct)} / ${pct(e.degradation_p95_pct)} / ${pct(e.degradation_worst_pct)}`, h("div", { class: e.unstable_count ? "unstable" : "muted" }, `unstable ${e.unstable_count ?? 0} of ${e.samples ?? 0}`))];
    })));
  return h("div", { class: "card" }, h("h2", {}, TITLES[tableName]),
    h("div", { class: "table-wrap" }, h("table", { class: "paper-table", id: `table-${tableName}` }, h("thead", {}, h("tr", {}, heads), h("tr", {}, sub)), h("tbody", {}, body))),
    h("h3", {}, "Distribution of the samples' degradation"), boxPlots(c.results.rows, c.strategies, tableName));
}

function nominalPlots(c) {
  const traces = c.nominal_traces || {};
  const names = Object.keys(traces);
  if (!names.length) return h("p", { class: "muted", id: "nominal-pending" }, "The nominal traces appear when the first chunk is done.");
  const wrap = h("div", { class: "grid", id: "nominal-traces" });
  for (const s of names) {
    const tr = traces[s];
    const f = plotFigure(`Nominal run, ${LABEL[s] || s}`, `nominal-${s}`, { caption: `The nominal simulated run of strategy ${SHORT[s] || s}: ${describeSeries([["Mref", tr.torque_ref_nm, "N·m"], ["measured M", tr.torque_nm, "N·m"]])}.` });
    f.fig.dataset.strategy = s;
    const el = f.el;
    wrap.append(f.fig);
    requestAnimationFrame(() => timePlot(el, { series: [{ label: "Mref [N·m]", stroke: COLOURS.ref, width: 1.6 }, { label: "measured M [N·m]", stroke: COLOURS.meas }],
      yLabel: "torque [N·m]", height: 220, data: [tr.time_s, tr.torque_ref_nm, tr.torque_nm] }));
  }
  return wrap;
}

export async function campaignPage(ctx) {
  const id = ctx.params[0];
  let c = await api(`/campaigns/${id}`);
  if (!ctx.alive()) return;
  const host = h("div", {});
  put(ctx.main, host);
  const draw = () => {
    host.replaceChildren();
    const nom = c.results.nominal || {};
    const agr = c.results.agreement || { agree: 0, of: 0 };
    const cancel = can("technician") && (c.status === "queued" || c.status === "running")
      ? h("button", { class: "secondary", id: "campaign-cancel", onclick: doCancel }, "Cancel campaign") : null;
    append(host, [h("h1", {}, `Campaign: ${c.name}`),
      h("div", { class: "card actions" }, badge(c.status, c.status), progressBar({ ...c.progress, status: c.status }), cancel,
        h("a", { class: "button secondary", href: `/api/v1/campaigns/${c.id}/report.pdf`, id: "campaign-report", target: "_blank" }, "PDF report")),
      c.error ? h("p", { class: "error" }, c.error) : null,
      h("div", { class: "card" }, dl([
        ["profile", c.definition.profile.name + (c.profile_id ? ` (profile ${c.profile_id})` : "")],
        ["device", c.device_id ? h("a", { href: `/devices/${c.device_id}` }, `device ${c.device_id}`) : "default actuator, sized to the profile"],
        ["job", c.job_id ? h("a", { href: `/jobs/${c.job_id}` }, `job ${c.job_id}`) : "–"],
        ["samples per row", String(c.samples_per_row)], ["seed", String(c.seed)],
        ["nominal e_rms", c.strategies.map((s) => `${SHORT[s]} ${nom[s]?.torque_rms_error_pct != null ? fmtNum(nom[s].torque_rms_error_pct, 3) + " %" : "–"}`).join(" · ")],
        ["agreement with the paper", h("span", { id: "campaign-agreement" }, `${agr.agree} of ${agr.of} verdicts`)],
        ["created", `${fmtTime(c.created_at)} by ${c.created_by || "–"}`], ["finished", fmtTime(c.finished_at)],
      ])),
      paperTable(c, "IV"), paperTable(c, "V"),
      h("div", { class: "card" }, h("h2", {}, "Nominal traces"), nominalPlots(c)),
      h("p", { class: "muted" }, "Verdict bands (physics.md sec. 8.6): worst of the paired extremes against the nominal e_rms — robust < 25 % (or < 0.25 % of max torque), less sensitive 25-50 %, sensitive 50-200 %, very sensitive > 200 % or unstable.")]);
  };
  draw();
  const ticker = setInterval(() => { const bar = host.querySelector("#campaign-progress"); if (bar && bar.tick) bar.tick(); }, 1000);
  ctx.onCleanup(() => clearInterval(ticker));
  if (c.status === "queued" || c.status === "running") {
    const es = new EventSource(`/api/v1/campaigns/${id}/events`);
    let busy = false, again = false;
    const refresh = async () => {
      if (busy) { again = true; return; }
      busy = true;
      try {
        do { again = false; const fresh = await api(`/campaigns/${id}`); if (ctx.alive()) { c = fresh; draw(); } } while (again && ctx.alive());
      } catch (err) { banner(err.message); } finally { busy = false; }
    };
    // each event moves the progress bar at once; the whole campaign (tables, box plots,
    // traces) is reloaded at most every RELOAD_MS and at the end: a 2000-run campaign sends
    // hundreds of events, and redrawing every plot for each made the page stutter
    let last = Date.now(), timer = null; // the campaign was just loaded
    const later = () => {
      if (timer) return;
      timer = setTimeout(() => { timer = null; last = Date.now(); refresh(); },
        Math.max(0, RELOAD_MS - (Date.now() - last)));
    };
    es.addEventListener("progress", (ev) => {
      const p = JSON.parse(ev.data);
      const done = p.status !== "queued" && p.status !== "running";
      const bar = host.querySelector("#campaign-progress");
      if (bar) bar.replaceWith(progressBar({ ...p, status: p.status }));
      c.progress = { ...c.progress, ...p };
      if (done) { es.close(); clearTimeout(timer); timer = null; refresh(); } else later();
    });
    ctx.onCleanup(() => { es.close(); clearTimeout(timer); });
  }
  async function doCancel() {
    try { await api(`/campaigns/${id}/cancel`, { method: "POST" }); c = await api(`/campaigns/${id}`); draw(); } catch (err) { banner(err.message); }
  }
}
