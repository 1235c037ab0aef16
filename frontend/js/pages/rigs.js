// Rigs and the live run: each rig's status, its interlocks (io_status, as its worker last
// reported them) and its run, refreshed every two seconds; the run it is running, live. A run
// that ends is said so at once (status, abort reason); the card never keeps showing it.
import { api, all } from "../api.js";
import { h, put, clear, badge, fmtTime } from "../dom.js";
import { liveRun } from "../live.js";
import { navigate } from "../router.js";
import { can, banner, field, input, textarea, select, showFieldErrors, clearFieldErrors, parseJsonField } from "../ui.js";
import { calibrationCard } from "../quality.js";
import { interlockPanel } from "../interlocks.js";
import { abortReason } from "../errors.js";

const TERMINAL = new Set(["finished", "aborted", "cancelled"]);

const REFRESH_MS = 2000;

function rigState(r) {
  return [
    h("div", { class: "actions" }, h("h2", { class: "rig-name" }, r.name), badge(r.status, r.status), r.simulated ? h("span", { class: "muted" }, "simulated") : null),
    r.description ? h("div", { class: "muted" }, r.description) : null,
    h("div", {}, `pressure limit ${r.pressure_limit_bar} bar · last heartbeat ${fmtTime(r.last_heartbeat_at)}`),
    r.current_run_id ? h("div", { dataset: { role: "rig-run" } }, "running ", h("a", { href: `/runs/${r.current_run_id}` }, `run ${r.current_run_id}`))
      : h("div", { class: "muted", dataset: { role: "rig-run" } }, "no run"),
  ];
}

export async function rigsPage(ctx) {
  const rigs = await all("/rigs");
  if (!ctx.alive()) return;
  put(ctx.main, h("h1", {}, "Rigs and live run"),
    can("admin") ? h("div", { class: "actions" }, h("a", { class: "button secondary", href: "/rigs/new" }, "New rig")) : null);
  const cards = h("div", { class: "cards", id: "rigs" });
  put(ctx.main, cards);
  if (!rigs.length) {
    put(cards, h("div", { class: "card empty", id: "rigs-empty" }, h("p", {}, "No rig is registered."),
      can("admin") ? h("p", {}, h("a", { href: "/rigs/new" }, "Register a rig")) : h("p", {}, "An admin registers rigs.")));
  }
  const views = new Map();
  for (const r of rigs) {
    const state = h("div", { dataset: { role: "rig-state" } }, rigState(r));
    const panel = interlockPanel(r.io_status, { id: `interlocks-${r.name}` });
    cards.append(h("div", { class: "card rig", dataset: { rig: r.name } }, state, panel,
      calibrationCard(r, { admin: can("admin"), onAdded: () => navigate("/", { replace: true }) }),
      can("admin") ? h("div", { class: "actions" }, h("a", { href: `/rigs/${encodeURIComponent(r.name)}/edit` }, "Edit")) : null));
    views.set(r.name, { state, panel });
  }
  const liveEl = h("div", { id: "live" });
  put(ctx.main, h("h2", {}, "Live"), liveEl);
  let following = null; // the run shown live
  let stopLive = null;
  let letGo = 0; // refreshes since the rig last showed the followed run
  const idle = () => {
    clear(liveEl).append(h("p", { class: "muted", id: "live-idle" }, "No run is running. Start one from a ", h("a", { href: "/jobs" }, "job"), "."));
  };
  async function follow(runId) {
    following = runId;
    const run = await api(`/runs/${runId}`, { background: true });
    if (!ctx.alive() || following !== runId) return;
    stopLive = liveRun(liveEl, run, { onEnd: () => { following = null; refresh(); } });
  }
  async function refresh() {
    let now;
    try { now = await all("/rigs", {}, { background: true }); } catch { return; }
    if (!ctx.alive()) return;
    for (const r of now) {
      const v = views.get(r.name);
      if (!v) continue;
      clear(v.state).append(...rigState(r).filter(Boolean));
      v.panel.update(r.io_status);
    }
    letGo = following && !now.some((r) => r.current_run_id === following) ? letGo + 1 : 0;
    if (letGo >= 2) {
      // the rig let go of the run two refreshes ago and its live stream has not said how it
      // ended (a lost connection): say it from the run itself
      const id = following;
      try {
        const run = await api(`/runs/${id}`, { background: true });
        if (ctx.alive() && following === id && TERMINAL.has(run.status)) {
          following = null;
          if (stopLive) { stopLive(); stopLive = null; }
          const why = run.abort_reason ? abortReason(run.abort_reason) : null;
          clear(liveEl).append(h("div", { id: "live-end", role: "status" }, h("p", { class: run.status === "finished" ? "" : "error" },
            h("a", { href: `/runs/${id}` }, `Run ${id}`), ` ${run.status}`, run.verdict ? `: ${run.verdict.toUpperCase()}` : "",
            why ? ` — ${why.plain}` : "")));
        }
      } catch { /* the next refresh asks again */ }
    }
    const running = now.find((r) => r.current_run_id)?.current_run_id ?? null;
    // a new run: follow it; the followed one ended: its live view says how, and stays until
    // another starts
    if (running && running !== following && !(stopLive && following)) {
      if (stopLive) { stopLive(); stopLive = null; }
      follow(running);
    }
  }
  const first = rigs.find((r) => r.current_run_id)?.current_run_id;
  if (first) await follow(first); else idle();
  const timer = setInterval(refresh, REFRESH_MS);
  ctx.onCleanup(() => { clearInterval(timer); if (stopLive) stopLive(); });
}

export async function rigFormPage(ctx) {
  const name = ctx.params[0] ? decodeURIComponent(ctx.params[0]) : null;
  const rig = name ? await api(`/rigs/${encodeURIComponent(name)}`) : null;
  if (!ctx.alive()) return;
  if (!can("admin")) { put(ctx.main, h("p", {}, "Only an admin edits rigs.")); return; }
  const form = h("form", { class: "grid card", id: "rig-form" },
    field("Name", input("name", rig?.name, { disabled: !!rig, required: true })),
    field("Status", select("status", [["", "(kept)"], ["offline", "offline"], ["maintenance", "maintenance"]], "")),
    field("Simulated", select("simulated", [["true", "yes"], ["false", "no"]], String(rig?.simulated ?? true))),
    field("Description", textarea("description", rig?.description, { style: "min-height:50px" })),
    field("Parameters (RigParameters, JSON)", textarea("parameters", rig ? JSON.stringify(rig.parameters, null, 2) : "", { style: "min-height:260px" }), "empty: the paper's defaults"),
    h("div", { class: "wide actions" }, h("button", { type: "submit" }, rig ? "Save" : "Create"), h("a", { href: "/" }, "Back")));
  form.addEventListener("submit", async (e) => {
    e.preventDefault(); clearFieldErrors(form);
    try {
      const body = { description: form.description.value, simulated: form.simulated.value === "true" };
      const params = parseJsonField(form, "parameters", { optional: true });
      if (params) body.parameters = params;
      if (form.status.value) body.status = form.status.value;
      const n = rig ? rig.name : form.name.value.trim();
      await api(`/rigs/${encodeURIComponent(n)}`, { method: "PUT", body, headers: rig ? { "If-Match": `"${rig.revision}"` } : {} });
      navigate("/");
    } catch (err) { if (err.status === 422) showFieldErrors(form, err); else if (err.status) banner(err.message); }
  });
  put(ctx.main, h("h1", {}, rig ? `Rig ${rig.name}` : "New rig"), form);
}
