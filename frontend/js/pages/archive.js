// The archive: filters in the URL (deep-linkable), paging, sortable columns (buttons in the
// headers, keyboard-operable, aria-sort on the header), each row links to its run; the
// filtered list as CSV (GET /runs.csv). An aborted or cancelled run is listed but not judged:
// no verdict, no RMS error shown.
import { api, all, qs } from "../api.js";
import { h, put, badge, fmtNum, fmtTime } from "../dom.js";
import { navigate } from "../router.js";
import { select, input, field } from "../ui.js";
import { isoToWall, wallToIso, timeZone } from "../time.js";

const FILTERS = ["verdict", "validity", "status", "device", "serial", "lot", "operator", "profile", "job", "rig", "since", "until"];
const PAGE = 25;

export async function archivePage(ctx) {
  const q = ctx.query;
  const params = Object.fromEntries(FILTERS.map((f) => [f, q.get(f) || ""]));
  const sort = q.get("sort") || "-queued_at";
  const offset = Math.max(0, Number(q.get("offset")) || 0);
  const [page, devices, profiles, jobs, rigs] = await Promise.all([
    api(`/runs${qs({ ...params, sort, limit: PAGE, offset })}`), all("/devices", { include_retired: true }),
    all("/profiles", { include_retired: true }), all("/jobs", { include_retired: true }), all("/rigs")]);
  if (!ctx.alive()) return;
  const dn = Object.fromEntries(devices.map((d) => [d.id, d]));
  const pn = Object.fromEntries(profiles.map((p) => [p.id, p]));
  const jn = Object.fromEntries(jobs.map((j) => [j.id, j]));
  const zone = timeZone();
  const form = h("form", { class: "filters card", id: "archive-filters", "aria-label": "Filter the archive" },
    field("Verdict", select("verdict", [["", "any"], ["pass", "pass"], ["marginal", "marginal"], ["fail", "fail"]], params.verdict)),
    field("Validity", select("validity", [["", "any"], ["valid", "valid"], ["degraded", "degraded"], ["invalid", "invalid"], ["unjudged", "not judged"]], params.validity)),
    field("Status", select("status", [["", "any"], ...["queued", "running", "waiting_for_operator", "finished", "aborted", "cancelled"].map((s) => [s, s])], params.status)),
    field("Device", select("device", [["", "any"], ...devices.map((d) => [d.id, d.serial])], params.device)),
    field("Serial", input("serial", params.serial, { maxlength: 100 }), "starts with"),
    field("Lot", input("lot", params.lot, { type: "number", min: 1 }), "id"),
    field("Operator", input("operator", params.operator, { maxlength: 200 }), "exactly; al* for names starting al"),
    field("Profile", select("profile", [["", "any"], ...profiles.map((p) => [p.id, `${p.name} v${p.version}`])], params.profile)),
    field("Job", select("job", [["", "any"], ...jobs.map((j) => [j.id, j.name])], params.job)),
    field("Rig", select("rig", [["", "any"], ...rigs.map((r) => [r.name, r.name])], params.rig)),
    field("From", input("since", isoToWall(params.since, zone), { type: "datetime-local" }), zone),
    field("To", input("until", isoToWall(params.until, zone), { type: "datetime-local" }), zone),
    h("div", { class: "actions" }, h("button", { type: "submit", id: "archive-apply" }, "Filter"), h("a", { href: "/archive" }, "Clear")));
  form.addEventListener("submit", (e) => {
    e.preventDefault();
    const next = {};
    for (const f of FILTERS) next[f] = f === "since" || f === "until" ? wallToIso(form[f].value, zone) : form[f].value;
    navigate(`/archive${qs({ ...next, sort: sort === "-queued_at" ? "" : sort })}`);
  });
  const go = (o) => `/archive${qs({ ...params, sort: sort === "-queued_at" ? "" : sort, offset: o || "" })}`;
  // a sortable header: the button sorts (Enter or Space on the keyboard), the header says how
  const th = (key, label) => {
    const cur = sort === key ? "asc" : sort === `-${key}` ? "desc" : null;
    const next = cur === "desc" ? key : `-${key}`;
    const state = cur ? (cur === "asc" ? "ascending" : "descending") : "none";
    return h("th", { class: "sortable", scope: "col", dataset: { sort: key }, "aria-sort": state },
      h("button", { type: "button", class: "sort", dataset: { sort: key },
        title: `sort by ${label}, ${cur === "desc" ? "ascending" : "descending"}`,
        onclick: () => navigate(`/archive${qs({ ...params, sort: next })}`) },
      label, h("span", { "aria-hidden": "true" }, cur ? (cur === "asc" ? " ▲" : " ▼") : " ↕")));
  };
  const col = (label, attrs = {}) => h("th", { scope: "col", ...attrs }, label);
  const rows = page.items.map((r) => {
    const d = dn[r.device_id]; const p = pn[r.profile_id]; const j = jn[r.job_id];
    const judged = r.status === "finished";
    return h("tr", { dataset: { run: r.id } },
      h("td", {}, h("a", { href: `/runs/${r.id}` }, `run ${r.id}`)), h("td", {}, badge(r.status)),
      h("td", {}, r.verdict ? badge(r.verdict) : h("span", { class: "muted" }, judged ? "no criteria" : "not judged"),
        r.verdict && (r.validity === "degraded" || r.validity === "invalid")
          ? h("span", { class: `validity ${r.validity}`, title: (r.validity_reasons || []).join("; ") }, ` ${r.validity}`) : null),
      h("td", {}, h("a", { href: `/devices/${r.device_id}/history`, class: "serial" }, r.serial ?? (d ? d.serial : String(r.device_id))),
        r.lot_id != null ? [" ", h("a", { href: `/lots/${r.lot_id}`, class: "lot-link", title: `the lot this run belongs to` }, `lot ${r.lot_id}`)] : null),
      h("td", {}, p ? `${p.name} v${p.version}` : r.profile_id), h("td", {}, j ? j.name : r.job_id), h("td", {}, r.rig),
      h("td", {}, r.operator || "–"), h("td", { class: "time" }, fmtTime(r.queued_at)), h("td", { class: "time" }, fmtTime(r.started_at)),
      h("td", { class: "time" }, fmtTime(r.finished_at)),
      h("td", { class: "num", title: judged ? null : "not judged: the run did not finish" }, judged ? fmtNum(r.metrics?.torque_rms_error_pct) : "–"));
  });
  const last = Math.min(page.total, offset + page.items.length);
  const filtered = FILTERS.some((f) => params[f]);
  put(ctx.main, h("h1", {}, "Archive"), form,
    h("div", { class: "actions" }, h("span", { id: "archive-count", role: "status" }, `${page.total} run(s)${page.total ? `, showing ${offset + 1}–${last}` : ""}`),
      page.total ? h("a", { class: "button secondary", id: "export-csv", href: `/api/v1/runs.csv${qs({ ...params, sort })}`, download: "" }, "Export CSV") : null));
  if (!page.items.length) {
    put(ctx.main, h("div", { class: "card empty", id: "archive-empty" },
      h("p", {}, filtered ? "No run matches these filters." : "The archive is empty: no run has been queued yet."),
      h("p", {}, filtered ? h("a", { href: "/archive" }, "Clear the filters") : ["Start a run from a ", h("a", { href: "/jobs" }, "job"), "."])));
    return;
  }
  put(ctx.main,
    h("div", { class: "card table-card" }, h("div", { class: "table-wrap", tabindex: "0", role: "region", "aria-label": "Runs (scrolls sideways)" },
      h("table", { id: "archive" }, h("caption", { class: "sr-only" }, `Runs ${offset + 1} to ${last} of ${page.total}`),
        h("thead", {}, h("tr", {}, th("id", "run"), th("status", "status"), th("verdict", "verdict"), col("unit (lot)"), col("profile"),
          col("job"), col("rig"), col("operator"), th("queued_at", "queued"), th("started_at", "started"), th("finished_at", "ended"), col("RMS error [%]", { class: "num" }))),
        h("tbody", {}, rows)))),
    h("p", { class: "muted", id: "archive-legend" }, "An aborted or cancelled run is listed and counted, but not judged: it has no verdict, its RMS error is not shown, and it is not in the pass rate of the overview."),
    h("nav", { class: "pager", "aria-label": "Pages" },
      offset > 0 ? h("a", { class: "button secondary", href: go(Math.max(0, offset - PAGE)), id: "prev-page" }, "Previous") : null,
      last < page.total ? h("a", { class: "button secondary", href: go(offset + PAGE), id: "next-page" }, "Next") : null));
}
