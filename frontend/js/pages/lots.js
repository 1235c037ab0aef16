// Lots (issue 17): the runs of one job queued together, one per serial. The list (/lots,
// ?job= for one job's) and one lot (/lots/{id}): its counts by outcome, its yield and its runs
// in the order of the serials, refreshed every 2 s while any run is pending.
import { api, qs } from "../api.js";
import { h, put, clear, badge, fmtTime, fmtNum, table, dl } from "../dom.js";

const POLL_MS = 2000;
const OUTCOMES = [["pass", "pass"], ["marginal", "marginal"], ["fail", "fail"], ["no_verdict", "no verdict"], ["pending", "pending"]];

const yieldText = (lot) => (lot.yield_pct == null ? "– (no unit judged yet)" : `${fmtNum(lot.yield_pct, 3)} %`);

export async function lotsPage(ctx) {
  const job = Number(ctx.query.get("job")) || null;
  const [page, theJob] = await Promise.all([api(`/lots${qs({ job: job || "", limit: 200 })}`), job ? api(`/jobs/${job}`).catch(() => null) : null]);
  if (!ctx.alive()) return;
  put(ctx.main, h("h1", {}, theJob ? `Lots of job ${theJob.name}` : "Lots"),
    h("p", { class: "muted" }, "A lot is started from a job's page (Start a lot): one run for each serial, in order.",
      job ? [" ", h("a", { href: "/lots" }, "every lot")] : null));
  if (!page.items.length) {
    put(ctx.main, h("div", { class: "card empty", id: "lots-empty" }, h("p", {}, "No lot yet."),
      h("p", {}, "Start one from a ", h("a", { href: job ? `/jobs/${job}` : "/jobs" }, "job"), ".")));
    return;
  }
  put(ctx.main, table(["lot", "job", "rig", "units", ...OUTCOMES.map(([, l]) => l), "yield", "created"].map((x) => h("th", { scope: "col" }, x)),
    page.items.map((l) => h("tr", { dataset: { lot: l.id } },
      h("td", {}, h("a", { href: `/lots/${l.id}` }, l.name)), h("td", {}, h("a", { href: `/jobs/${l.job_id}` }, `job ${l.job_id}`)),
      h("td", {}, l.rig), h("td", { class: "num" }, String(l.size)),
      OUTCOMES.map(([k]) => h("td", { class: "num" }, String(l.counts[k]))),
      h("td", { class: "num" }, l.yield_pct == null ? "–" : `${fmtNum(l.yield_pct, 3)} %`),
      h("td", { class: "time" }, fmtTime(l.created_at)))), { id: "lots" }),
  page.total > page.items.length ? h("p", { class: "muted" }, `the newest ${page.items.length} of ${page.total}`) : null);
}

export async function lotPage(ctx) {
  const id = Number(ctx.params[0]);
  let lot = await api(`/lots/${id}`);
  const job = await api(`/jobs/${lot.job_id}`).catch(() => null);
  if (!ctx.alive()) return;
  const body = h("div", { id: "lot-body" });
  const live = h("p", { class: "muted", id: "lot-refresh", role: "status" });
  put(ctx.main, h("h1", {}, `Lot: ${lot.name}`),
    h("div", { class: "card" }, dl([
      ["job", job ? h("a", { href: `/jobs/${job.id}`, id: "lot-job" }, job.name) : `job ${lot.job_id}`],
      ["rig", h("span", { id: "lot-rig" }, lot.rig)], ["units", String(lot.size)],
      ["created", `${fmtTime(lot.created_at)}${lot.created_by ? ` by ${lot.created_by}` : ""}`],
      ["archive", h("a", { href: `/archive${qs({ lot: lot.id })}`, id: "lot-archive" }, "the lot's runs in the archive")],
    ])), live, body);
  let timer = null;
  let stopped = false;
  ctx.onCleanup(() => { stopped = true; clearTimeout(timer); });
  const draw = () => {
    clear(body).append(
      h("h2", {}, "Outcomes"),
      h("div", { class: "card" }, dl([...OUTCOMES.map(([k, label]) => [label, h("span", { class: "lot-count", dataset: { count: k }, id: `lot-count-${k}` }, String(lot.counts[k]))]),
        ["yield", h("strong", { id: "lot-yield" }, yieldText(lot))]]),
      h("p", { class: "muted" }, "yield: passed ÷ judged (pass, marginal, fail); a run without a verdict (aborted, cancelled, no criteria) is not in it")),
      h("h2", {}, "Runs, in the order of the serials"),
      table(["#", "serial", "status", "result", "run"].map((x) => h("th", { scope: "col" }, x)), lot.runs.map((r, i) => h("tr", { dataset: { run: r.id, status: r.status } },
        h("td", { class: "num" }, String(i + 1)),
        h("td", {}, h("a", { href: `/devices/${r.device_id}/history` }, r.serial ?? `unit ${r.device_id}`)),
        h("td", {}, badge(r.status)),
        h("td", {}, r.verdict ? h("span", { class: `badge ${r.verdict}` }, r.verdict_label || r.verdict) : h("span", { class: "muted" }, r.verdict_label || "–")),
        h("td", {}, h("a", { href: `/runs/${r.id}` }, `run ${r.id}`)))), { id: "lot-runs" }));
    live.textContent = lot.counts.pending ? `${lot.counts.pending} run(s) still to come: refreshed every ${POLL_MS / 1000} s` : "Every run of the lot has ended.";
    body.dataset.pending = String(lot.counts.pending);
  };
  draw();
  const poll = async () => {
    if (stopped || !ctx.alive()) return;
    try {
      const next = await api(`/lots/${id}`);
      if (stopped || !ctx.alive()) return;
      lot = next;
      draw();
    } catch (err) { live.textContent = `Could not refresh: ${err.message}`; }
    if (lot.counts.pending && !stopped) timer = setTimeout(poll, POLL_MS);
  };
  if (lot.counts.pending) timer = setTimeout(poll, POLL_MS);
}
