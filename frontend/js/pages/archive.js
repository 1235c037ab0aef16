// The archive: filters in the URL (deep-linkable), paging, sortable columns, each row links to
// its run; the filtered list as CSV (GET /runs.csv).
import { api, all, qs } from "../api.js";
import { h, badge, fmtNum, fmtTime } from "../dom.js";
import { navigate } from "../router.js";
import { select, input, field } from "../ui.js";

const FILTERS = ["verdict", "status", "device", "profile", "job", "rig", "since", "until"];
const SORTABLE = { id: "run", status: "status", verdict: "verdict", queued_at: "queued", started_at: "started", finished_at: "ended" };
const PAGE = 25;

function toIso(local) { if (!local) return ""; const d = new Date(local); return Number.isNaN(d.getTime()) ? "" : d.toISOString(); }
function toLocal(iso) {
  if (!iso) return ""; const d = new Date(iso); if (Number.isNaN(d.getTime())) return "";
  const p = (n) => String(n).padStart(2, "0");
  return `${d.getFullYear()}-${p(d.getMonth() + 1)}-${p(d.getDate())}T${p(d.getHours())}:${p(d.getMinutes())}`;
}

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
  const form = h("form", { class: "filters card", id: "archive-filters" },
    field("Verdict", select("verdict", [["", "any"], ["pass", "pass"], ["marginal", "marginal"], ["fail", "fail"]], params.verdict)),
    field("Status", select("status", [["", "any"], ...["queued", "running", "finished", "aborted", "cancelled"].map((s) => [s, s])], params.status)),
    field("Device", select("device", [["", "any"], ...devices.map((d) => [d.id, d.serial])], params.device)),
    field("Profile", select("profile", [["", "any"], ...profiles.map((p) => [p.id, `${p.name} v${p.version}`])], params.profile)),
    field("Job", select("job", [["", "any"], ...jobs.map((j) => [j.id, j.name])], params.job)),
    field("Rig", select("rig", [["", "any"], ...rigs.map((r) => [r.name, r.name])], params.rig)),
    field("From", input("since", toLocal(params.since), { type: "datetime-local" })),
    field("To", input("until", toLocal(params.until), { type: "datetime-local" })),
    h("div", { class: "actions" }, h("button", { type: "submit", id: "archive-apply" }, "Filter"), h("a", { href: "/archive" }, "Clear")));
  form.addEventListener("submit", (e) => {
    e.preventDefault();
    const next = {};
    for (const f of FILTERS) next[f] = f === "since" || f === "until" ? toIso(form[f].value) : form[f].value;
    navigate(`/archive${qs({ ...next, sort: sort === "-queued_at" ? "" : sort })}`);
  });
  const go = (o) => `/archive${qs({ ...params, sort: sort === "-queued_at" ? "" : sort, offset: o || "" })}`;
  const th = (key, label) => {
    const cur = sort === key ? "asc" : sort === `-${key}` ? "desc" : null;
    const next = cur === "desc" ? key : `-${key}`;
    return h("th", { class: "sortable", dataset: { sort: key }, "aria-sort": cur ? (cur === "asc" ? "ascending" : "descending") : "none",
      onclick: () => navigate(`/archive${qs({ ...params, sort: next })}`) }, label, cur ? (cur === "asc" ? " ▲" : " ▼") : "");
  };
  const rows = page.items.map((r) => {
    const d = dn[r.device_id]; const p = pn[r.profile_id]; const j = jn[r.job_id];
    return h("tr", { dataset: { run: r.id } },
      h("td", {}, h("a", { href: `/runs/${r.id}` }, `run ${r.id}`)), h("td", {}, badge(r.status)), h("td", {}, r.verdict ? badge(r.verdict) : "–"),
      h("td", {}, d ? d.serial : r.device_id), h("td", {}, p ? `${p.name} v${p.version}` : r.profile_id), h("td", {}, j ? j.name : r.job_id), h("td", {}, r.rig),
      h("td", {}, r.operator || "–"), h("td", {}, fmtTime(r.queued_at)), h("td", {}, fmtTime(r.started_at)), h("td", {}, fmtTime(r.finished_at)),
      h("td", { class: "num" }, fmtNum(r.metrics?.torque_rms_error_pct)));
  });
  const last = Math.min(page.total, offset + page.items.length);
  ctx.main.append(h("h1", {}, "Archive"), form,
    h("div", { class: "actions" }, h("span", { id: "archive-count" }, `${page.total} run(s)${page.total ? `, showing ${offset + 1}–${last}` : ""}`),
      h("a", { class: "button secondary", id: "export-csv", href: `/api/v1/runs.csv${qs({ ...params, sort })}`, download: "" }, "Export CSV")),
    h("div", { class: "table-wrap" }, h("table", { id: "archive" },
      h("thead", {}, h("tr", {}, th("id", "run"), th("status", "status"), th("verdict", "verdict"), h("th", {}, "device"), h("th", {}, "profile"),
        h("th", {}, "job"), h("th", {}, "rig"), h("th", {}, "operator"), th("queued_at", "queued"), th("started_at", "started"), th("finished_at", "ended"), h("th", { class: "num" }, "RMS error [%]"))),
      h("tbody", {}, rows))),
    h("div", { class: "pager" },
      offset > 0 ? h("a", { class: "button secondary", href: go(Math.max(0, offset - PAGE)), id: "prev-page" }, "Previous") : null,
      last < page.total ? h("a", { class: "button secondary", href: go(offset + PAGE), id: "next-page" }, "Next") : null));
  void SORTABLE;
}
