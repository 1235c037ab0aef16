// Rigs and the live run: each rig's status; the run it is running, live.
import { api, all } from "../api.js";
import { h, clear, badge, fmtTime } from "../dom.js";
import { liveRun } from "../live.js";
import { navigate } from "../router.js";
import { can, banner, field, input, textarea, select, showFieldErrors, clearFieldErrors, parseJsonField } from "../ui.js";
import { calibrationCard } from "../quality.js";

export async function rigsPage(ctx) {
  const rigs = await all("/rigs");
  if (!ctx.alive()) return;
  ctx.main.append(h("h1", {}, "Rigs and live run"),
    can("admin") ? h("div", { class: "actions" }, h("a", { class: "button secondary", href: "/rigs/new" }, "New rig")) : null);
  const cards = h("div", { class: "cards", id: "rigs" });
  ctx.main.append(cards);
  const liveEl = h("div", { id: "live" });
  let running = null;
  for (const r of rigs) {
    cards.append(h("div", { class: "card rig", dataset: { rig: r.name } },
      h("div", { class: "actions" }, h("strong", {}, r.name), badge(r.status, r.status), r.simulated ? h("span", { class: "muted" }, "simulated") : null),
      h("div", { class: "muted" }, r.description),
      h("div", {}, `pressure limit ${r.pressure_limit_bar} bar · last heartbeat ${fmtTime(r.last_heartbeat_at)}`),
      r.current_run_id ? h("div", {}, "running ", h("a", { href: `/runs/${r.current_run_id}` }, `run ${r.current_run_id}`)) : h("div", { class: "muted" }, "no run"),
      calibrationCard(r, { admin: can("admin"), onAdded: () => navigate("/", { replace: true }) }),
      can("admin") ? h("div", { class: "actions" }, h("a", { href: `/rigs/${encodeURIComponent(r.name)}/edit` }, "Edit")) : null));
    if (r.current_run_id && !running) running = r.current_run_id;
  }
  ctx.main.append(h("h2", {}, "Live"), liveEl);
  if (running) {
    const run = await api(`/runs/${running}`);
    if (!ctx.alive()) return;
    ctx.onCleanup(liveRun(liveEl, run, { onEnd: () => setTimeout(() => ctx.alive() && navigate("/", { replace: true }), 1500) }));
  } else {
    liveEl.append(h("p", { class: "muted" }, "No run is running. Start one from a ", h("a", { href: "/jobs" }, "job"), "."));
    // look again for a run starting
    const timer = setInterval(async () => {
      try { const rs = await all("/rigs"); if (rs.some((r) => r.current_run_id) && ctx.alive()) navigate("/", { replace: true }); } catch { /* shown elsewhere */ }
    }, 3000);
    ctx.onCleanup(() => clearInterval(timer));
  }
}

export async function rigFormPage(ctx) {
  const name = ctx.params[0] ? decodeURIComponent(ctx.params[0]) : null;
  const rig = name ? await api(`/rigs/${encodeURIComponent(name)}`) : null;
  if (!ctx.alive()) return;
  if (!can("admin")) { ctx.main.append(h("p", {}, "Only an admin edits rigs.")); return; }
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
    } catch (err) { if (err.status === 422) showFieldErrors(form, err); else banner(err.message); }
  });
  ctx.main.append(h("h1", {}, rig ? `Rig ${rig.name}` : "New rig"), form);
}
