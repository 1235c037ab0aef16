// Profile create / edit (a new version) and CSV import, each with a preview plot; the API's
// validation messages are shown next to the fields, and for CSV next to the offending rows.
import { api, qs } from "../api.js";
import { h, clear } from "../dom.js";
import { profilePlot } from "../profile_plot.js";
import { navigate } from "../router.js";
import { can, banner, field, input, textarea, select, showFieldErrors, clearFieldErrors } from "../ui.js";

function curveText(c) { return c ? c.angle_deg.map((a, i) => `${a},${c.torque_nm[i]}`).join("\n") : ""; }

function parseCurve(text) {
  const out = { angle_deg: [], torque_nm: [] };
  for (const line of text.split(/\r?\n/)) {
    const t = line.trim(); if (!t) continue;
    const [a, m] = t.split(/[,;\t ]+/).map(Number);
    out.angle_deg.push(a); out.torque_nm.push(m);
  }
  return out;
}

function finite(c) {
  const o = { angle_deg: [], torque_nm: [] };
  c.angle_deg.forEach((a, i) => { if (Number.isFinite(a) && Number.isFinite(c.torque_nm[i])) { o.angle_deg.push(a); o.torque_nm.push(c.torque_nm[i]); } });
  return o;
}

function previewer(ctx, el) {
  let u = null;
  ctx.onCleanup(() => u && u.destroy());
  return (opening, closing) => {
    if (u) { u.destroy(); u = null; }
    clear(el);
    const o = finite(opening); const c = finite(closing);
    if (!o.angle_deg.length && !c.angle_deg.length) { el.append(h("p", { class: "muted" }, "Nothing to preview yet.")); return; }
    u = profilePlot(el, o, c, null, { height: 280 });
  };
}

export async function profileFormPage(ctx) {
  if (!can("technician")) { ctx.main.append(h("p", {}, "Your role cannot create or edit profiles.")); return; }
  const base = ctx.params[0] ? await api(`/profiles/${ctx.params[0]}`) : null;
  if (!ctx.alive()) return;
  const plotEl = h("div", { id: "preview-plot" });
  const preview = previewer(ctx, plotEl);
  const form = h("form", { class: "grid card", id: "profile-form" },
    field("Name", input("name", base?.name, { required: true, disabled: !!base })),
    field("Valve type", input("valve_type", base?.valve_type ?? "ball")),
    field("Description", textarea("description", base?.description, { style: "min-height:50px" })),
    field("Opening curve", textarea("opening", curveText(base?.opening), { style: "min-height:160px" }), "one 'angle_deg,torque_nm' per line"),
    field("Closing curve", textarea("closing", curveText(base?.closing), { style: "min-height:160px" }), "one 'angle_deg,torque_nm' per line"),
    h("div", { class: "wide plot" }, h("h3", {}, "Preview"), plotEl),
    h("div", { class: "wide actions" }, h("button", { type: "submit", id: "profile-save" }, base ? `Save as version ${base.version + 1}` : "Create"),
      h("a", { href: base ? `/profiles/${base.id}` : "/profiles" }, "Cancel")));
  const refresh = () => preview(parseCurve(form.opening.value), parseCurve(form.closing.value));
  form.opening.addEventListener("input", refresh); form.closing.addEventListener("input", refresh);
  form.addEventListener("submit", async (e) => {
    e.preventDefault(); clearFieldErrors(form);
    const body = { description: form.description.value, valve_type: form.valve_type.value,
      opening: parseCurve(form.opening.value), closing: parseCurve(form.closing.value) };
    try {
      const p = base
        ? await api(`/profiles/${base.id}`, { method: "PUT", body, headers: { "If-Match": `"${base.version}"` } })
        : await api("/profiles", { method: "POST", body: { ...body, name: form.name.value } });
      navigate(`/profiles/${p.id}`);
    } catch (err) { if (err.status === 422) showFieldErrors(form, err); else banner(err.message); }
  });
  ctx.main.append(h("h1", {}, base ? `New version of ${base.name}` : "New profile"), form);
  refresh();
}

const DELIMS = { ",": ",", ";": ";", tab: "\t" };

export async function profileImportPage(ctx) {
  if (!can("technician")) { ctx.main.append(h("p", {}, "Your role cannot import profiles.")); return; }
  const plotEl = h("div", { id: "preview-plot" });
  const preview = previewer(ctx, plotEl);
  const rowsEl = h("div", { id: "csv-rows" });
  const file = h("input", { type: "file", id: "csv-file", accept: ".csv,text/csv,text/plain" });
  const form = h("form", { class: "grid card", id: "import-form" },
    field("Name", input("name", ctx.query.get("name") || "", { required: true })),
    field("Description", input("description", "")),
    field("Delimiter", select("delimiter", [[",", "comma ,"], [";", "semicolon ;"], ["tab", "tab"]], ",")),
    field("Decimal mark", select("decimal", [[".", "point ."], [",", "comma ,"]], ".")),
    field("If the name exists", select("new_version", [["false", "refuse"], ["true", "add a new version"]], "false")),
    field("CSV file", file),
    field("CSV text", textarea("csv", "", { style: "min-height:160px", placeholder: "angle_deg,opening_torque_nm,closing_torque_nm\n0,5000,5000\n…" }), "header angle_deg,opening_torque_nm,closing_torque_nm"),
    h("div", { class: "wide plot" }, h("h3", {}, "Preview"), plotEl),
    h("div", { class: "wide" }, rowsEl),
    h("div", { class: "wide actions" }, h("button", { type: "submit", id: "import-submit" }, "Import"), h("a", { href: "/profiles" }, "Cancel")));

  function parsed() {
    const delim = DELIMS[form.delimiter.value]; const dec = form.decimal.value;
    const lines = form.csv.value.split(/\r?\n/);
    const rows = []; const opening = { angle_deg: [], torque_nm: [] }; const closing = { angle_deg: [], torque_nm: [] };
    lines.forEach((text, i) => {
      if (i === 0 || !text.trim()) { rows.push({ line: i + 1, text, header: i === 0 }); return; }
      const cells = text.split(delim).map((c) => Number((dec === "," ? c.replace(",", ".") : c).trim()));
      rows.push({ line: i + 1, text });
      opening.angle_deg.push(cells[0]); opening.torque_nm.push(cells[1]);
      closing.angle_deg.push(cells[0]); closing.torque_nm.push(cells[2]);
    });
    return { rows, opening, closing };
  }

  function showRows(rows, errors = {}) {
    clear(rowsEl);
    if (rows.length <= 1 && !rows[0]?.text) return;
    const shown = rows.filter((r, i) => i < 2000 || errors[r.line]);
    rowsEl.append(h("div", { class: "table-wrap" }, h("table", { class: "csv-rows" },
      h("thead", {}, h("tr", {}, h("th", {}, "line"), h("th", {}, "CSV"), h("th", {}, "problem"))),
      h("tbody", {}, shown.map((r) => h("tr", { class: errors[r.line] ? "bad" : "", dataset: { line: r.line } },
        h("td", { class: "num" }, r.line), h("td", {}, r.text), h("td", { class: "error" }, (errors[r.line] || []).join("; "))))))));
    if (rows.length > shown.length) rowsEl.append(h("p", { class: "muted" }, `${rows.length - shown.length} more rows not shown.`));
  }

  const refresh = () => { const p = parsed(); preview(p.opening, p.closing); showRows(p.rows); };
  for (const n of ["csv", "delimiter", "decimal"]) form[n].addEventListener("input", refresh);
  file.addEventListener("change", async () => {
    const f = file.files[0]; if (!f) return;
    form.csv.value = await f.text();
    if (!form.name.value) form.name.value = f.name.replace(/\.[^.]*$/, "");
    refresh();
  });
  form.addEventListener("submit", async (e) => {
    e.preventDefault(); clearFieldErrors(form);
    try {
      const p = await api(`/profiles/import${qs({ name: form.name.value, description: form.description.value, delimiter: form.delimiter.value === "tab" ? "tab" : form.delimiter.value, decimal: form.decimal.value, new_version: form.new_version.value })}`,
        { method: "POST", body: form.csv.value, headers: { "Content-Type": "text/csv" } });
      navigate(`/profiles/${p.id}`);
    } catch (err) {
      if (err.status !== 422) { banner(err.message); return; }
      const byLine = {}; const other = [];
      for (const d of err.detail) { if (d.line) (byLine[d.line] ||= []).push(d.msg); else other.push(d); }
      showRows(parsed().rows, byLine);
      if (Object.keys(byLine).length) banner(`The CSV has ${Object.keys(byLine).length} row(s) with problems: see the messages next to them.`);
      if (other.length) {
        const q = other.filter((d) => d.loc && d.loc[0] === "query");
        for (const d of q) { const f = form.querySelector(`[name="${d.loc[1]}"]`); if (f) { f.classList.add("invalid"); f.insertAdjacentElement("afterend", h("div", { class: "field-error" }, d.msg)); } }
        const rest = other.filter((d) => !q.includes(d)).map((d) => d.msg).join("; ");
        if (rest) { form.csv.classList.add("invalid"); form.csv.insertAdjacentElement("afterend", h("div", { class: "field-error", id: "csv-error" }, rest)); }
        if (!Object.keys(byLine).length) banner("The import was refused: see the messages next to the fields.");
      }
    }
  });
  ctx.main.append(h("h1", {}, "Import a profile from CSV"), form);
}
