// Profiles: the list, and one profile's curves with its six torque points.
import { api, all, qs } from "../api.js";
import { h, put, fmtNum, fmtTime, table } from "../dom.js";
import { profilePlot } from "../profile_plot.js";
import { describeSeries } from "../plots.js";
import { navigate } from "../router.js";
import { can, banner } from "../ui.js";

const SIX = ["BTO", "RTO", "ETO", "BTC", "RTC", "ETC"];

export async function profilesPage(ctx) {
  const showAll = ctx.query.get("versions") === "all";
  const retired = ctx.query.get("retired") === "1";
  const items = await all("/profiles", { latest: !showAll, include_retired: retired });
  if (!ctx.alive()) return;
  put(ctx.main, h("h1", {}, "Profiles"),
    h("div", { class: "actions" },
      can("technician") ? [h("a", { class: "button", href: "/profiles/new", id: "new-profile" }, "New profile"),
        h("a", { class: "button secondary", href: "/profiles/import", id: "import-profile" }, "Import CSV")] : null,
      h("a", { href: `/profiles${qs({ versions: showAll ? "" : "all", retired: retired ? "1" : "" })}` }, showAll ? "latest versions only" : "all versions"),
      h("a", { href: `/profiles${qs({ versions: showAll ? "all" : "", retired: retired ? "" : "1" })}` }, retired ? "hide retired" : "show retired")),
    table(["name", "version", "valve", "run [deg]", "max [N·m]", ...SIX, "source", "created"], items.map((p) => h("tr", { dataset: { id: p.id } },
      h("td", {}, h("a", { href: `/profiles/${p.id}` }, p.name), p.retired ? " (retired)" : ""), h("td", { class: "num" }, p.version),
      h("td", {}, p.valve_type), h("td", { class: "num" }, fmtNum(p.run_deg)), h("td", { class: "num" }, fmtNum(p.max_torque_nm)),
      ...SIX.map((k) => h("td", { class: "num" }, fmtNum(p.six_points_nm[k]))), h("td", {}, p.source), h("td", {}, fmtTime(p.created_at)))), { id: "profiles" }));
}

export async function profilePage(ctx) {
  const p = await api(`/profiles/${ctx.params[0]}`);
  if (!ctx.alive()) return;
  const plotEl = h("div", { id: "profile-plot", "aria-hidden": "true" });
  put(ctx.main, h("h1", {}, `${p.name} `, h("span", { class: "muted" }, `version ${p.version}${p.latest ? " (latest)" : ""}${p.retired ? ", retired" : ""}`)),
    h("p", {}, p.description),
    h("div", { class: "actions" },
      can("technician") ? [h("a", { class: "button", href: `/profiles/${p.id}/edit`, id: "edit-profile" }, "Edit (new version)"),
        h("button", { class: "secondary", id: "retire-profile", onclick: retire }, p.retired ? "Restore" : "Retire")] : null,
      h("a", { class: "button secondary", href: `/api/v1/profiles/${p.id}/csv`, download: "" }, "Download CSV"),
      h("a", { href: `/archive${qs({ profile: p.id })}` }, "Runs of this version")),
    h("figure", { class: "plot", "aria-labelledby": "profile-plot-title", "aria-describedby": "profile-plot-caption" },
      h("h2", { id: "profile-plot-title", class: "plot-title" }, "Opening and closing torque, with the six torque points"), plotEl,
      h("figcaption", { class: "plot-summary", id: "profile-plot-caption" },
        `${describeSeries([["opening torque", p.opening.torque_nm, "N·m"], ["closing torque", p.closing.torque_nm, "N·m"]])} over ${fmtNum(p.run_deg)} deg; the six torque points are in the table below.`)),
    table(SIX.map((k) => h("th", { scope: "col", class: "num" }, k)), [h("tr", {}, SIX.map((k) => h("td", { class: "num" }, fmtNum(p.six_points_nm[k]))))], { id: "six-points" }),
    h("p", { class: "muted" }, `${p.n_points_opening} opening and ${p.n_points_closing} closing points · run ${p.run_deg} deg · valve ${p.valve_type} · ${p.source}`));
  const u = profilePlot(plotEl, p.opening, p.closing, p.six_points_nm);
  ctx.onCleanup(() => u.destroy());

  async function retire() {
    try { await api(`/profiles/${p.id}/retire`, { method: "POST", body: { retired: !p.retired } }); navigate(location.pathname, { replace: true }); } catch (err) { banner(err.message); }
  }
}
