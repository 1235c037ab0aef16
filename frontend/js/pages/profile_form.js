// Profile create / edit (a new version) and CSV import, each with a preview plot; the API's
// validation messages are shown next to the fields, and for CSV next to the offending rows.
import { api, all, qs } from "../api.js";
import { h, put, clear } from "../dom.js";
import { profilePlot } from "../profile_plot.js";
import { navigate } from "../router.js";
import { can, banner, field, input, textarea, select, showFieldErrors, clearFieldErrors } from "../ui.js";
import { wordsOf } from "../errors.js";
import { describeSeries } from "../plots.js";

const VALVE_TYPES = ["ball", "butterfly", "plug", "gate", "globe"];

function curveText(c) { return c ? c.angle_deg.map((a, i) => `${a},${c.torque_nm[i]}`).join("\n") : ""; }

// the points of a curve text, one "angle,torque" per line, and the line number of each
function parseCurve(text) {
  const out = { angle_deg: [], torque_nm: [], lines: [] };
  text.split(/\r?\n/).forEach((line, k) => {
    const t = line.trim(); if (!t) return;
    const [a, m] = t.split(/[,;\t ]+/).map(Number);
    out.angle_deg.push(a); out.torque_nm.push(m); out.lines.push(k + 1);
  });
  return out;
}

// the valve type: one of the usual, or any other typed in (a datalist suggests)
function valveTypeInput(value) {
  const el = input("valve_type", value ?? "ball", { list: "valve-types", required: true, autocomplete: "off" });
  return [el, h("datalist", { id: "valve-types" }, VALVE_TYPES.map((v) => h("option", { value: v })))];
}

// "a profile named X exists": in words, with the way to a new version
async function duplicateName(name) {
  let latest = null;
  try { latest = (await all("/profiles", { latest: true, include_retired: true })).find((p) => p.name === name) || null; } catch { /* said without the link */ }
  return h("span", {}, `A profile named “${name}” already exists${latest ? ` (version ${latest.version})` : ""}. Profiles are never overwritten: `,
    latest ? h("a", { href: `/profiles/${latest.id}/edit`, id: "new-version-link" }, `save your curves as version ${latest.version + 1} of it`) : "open it and choose “Edit (new version)”",
    ", or choose another name.");
}

function finite(c) {
  const o = { angle_deg: [], torque_nm: [] };
  c.angle_deg.forEach((a, i) => { if (Number.isFinite(a) && Number.isFinite(c.torque_nm[i])) { o.angle_deg.push(a); o.torque_nm.push(c.torque_nm[i]); } });
  return o;
}

// the preview plot and its caption in words (the plot's text alternative)
function previewer(ctx, el, caption) {
  let u = null;
  ctx.onCleanup(() => u && u.destroy());
  return (opening, closing) => {
    if (u) { u.destroy(); u = null; }
    clear(el);
    const o = finite(opening); const c = finite(closing);
    if (!o.angle_deg.length && !c.angle_deg.length) { caption.textContent = "Nothing to preview yet."; return; }
    caption.textContent = `${o.angle_deg.length} opening and ${c.angle_deg.length} closing points: ` +
      `${describeSeries([["opening torque", o.torque_nm, "N·m"], ["closing torque", c.torque_nm, "N·m"], ["angle", [...o.angle_deg, ...c.angle_deg], "deg"]])}.`;
    u = profilePlot(el, o, c, null, { height: 280 });
  };
}

function previewFigure(plotEl, caption) {
  return h("figure", { class: "wide plot", "aria-labelledby": "preview-title", "aria-describedby": "preview-caption" },
    h("h2", { class: "plot-title", id: "preview-title" }, "Preview"), plotEl, caption);
}

// where in a curve textarea a detail points: its line ("line 3 (angle)"), not the API's index
function curveLocate(body) {
  return (field, rest) => {
    if ((field !== "opening" && field !== "closing") || !rest.length) return null;
    const [what, index] = rest;
    const name = { angle_deg: "angle", torque_nm: "torque" }[what] || what;
    const line = typeof index === "number" ? body[field].lines[index] : null;
    return line ? `line ${line} (${name})` : String(name);
  };
}

export async function profileFormPage(ctx) {
  if (!can("technician")) { put(ctx.main, h("p", {}, "Your role cannot create or edit profiles.")); return; }
  const base = ctx.params[0] ? await api(`/profiles/${ctx.params[0]}`) : null;
  if (!ctx.alive()) return;
  const plotEl = h("div", { id: "preview-plot", "aria-hidden": "true" });
  const caption = h("figcaption", { class: "plot-summary", id: "preview-caption" });
  const preview = previewer(ctx, plotEl, caption);
  const [valveType, valveList] = valveTypeInput(base?.valve_type);
  const form = h("form", { class: "grid card", id: "profile-form" },
    field("Name", input("name", base?.name, { required: true, disabled: !!base })),
    field("Valve type", valveType, "ball, butterfly, plug, …"), valveList,
    field("Description", textarea("description", base?.description, { style: "min-height:50px" })),
    field("Opening curve", textarea("opening", curveText(base?.opening), { style: "min-height:160px" }), "one 'angle_deg,torque_nm' per line"),
    field("Closing curve", textarea("closing", curveText(base?.closing), { style: "min-height:160px" }), "one 'angle_deg,torque_nm' per line"),
    previewFigure(plotEl, caption),
    h("div", { class: "wide actions" }, h("button", { type: "submit", id: "profile-save" }, base ? `Save as version ${base.version + 1}` : "Create"),
      h("a", { href: base ? `/profiles/${base.id}` : "/profiles" }, "Cancel")));
  const refresh = () => preview(parseCurve(form.opening.value), parseCurve(form.closing.value));
  form.opening.addEventListener("input", refresh); form.closing.addEventListener("input", refresh);
  form.addEventListener("submit", async (e) => {
    e.preventDefault(); clearFieldErrors(form);
    const curve = (c) => ({ angle_deg: c.angle_deg, torque_nm: c.torque_nm });
    const body = { description: form.description.value, valve_type: form.valve_type.value,
      opening: parseCurve(form.opening.value), closing: parseCurve(form.closing.value) };
    const payload = { ...body, opening: curve(body.opening), closing: curve(body.closing) };
    try {
      const p = base
        ? await api(`/profiles/${base.id}`, { method: "PUT", body: payload, headers: { "If-Match": `"${base.version}"` } })
        : await api("/profiles", { method: "POST", body: { ...payload, name: form.name.value } });
      navigate(`/profiles/${p.id}`);
    } catch (err) {
      if (err.status === 409 && err.detail.some((d) => d.type === "duplicate")) {
        const words = await duplicateName(form.name.value.trim());
        showFieldErrors(form, null, { extra: { name: ["already exists"] } });
        form.querySelector(".field-error[data-field=name]").replaceChildren(words);
        banner("That name is taken: see the message next to it.");
      } else if (err.status === 422) showFieldErrors(form, err, { locate: curveLocate(body) });
      else banner(err.message);
    }
  });
  put(ctx.main, h("h1", {}, base ? `New version of ${base.name}` : "New profile"), form);
  refresh();
}

const DELIMS = { ",": ",", ";": ";", tab: "\t" };

export async function profileImportPage(ctx) {
  if (!can("technician")) { put(ctx.main, h("p", {}, "Your role cannot import profiles.")); return; }
  const plotEl = h("div", { id: "preview-plot", "aria-hidden": "true" });
  const caption = h("figcaption", { class: "plot-summary", id: "preview-caption" });
  const preview = previewer(ctx, plotEl, caption);
  const rowsEl = h("div", { id: "csv-rows" });
  const file = h("input", { type: "file", id: "csv-file", accept: ".csv,text/csv,text/plain" });
  const [importValve, importValveList] = valveTypeInput(ctx.query.get("valve_type") || "ball");
  const form = h("form", { class: "grid card", id: "import-form" },
    field("Name", input("name", ctx.query.get("name") || "", { required: true })),
    field("Description", input("description", "")),
    field("Valve type", importValve, "ball, butterfly, plug, …"), importValveList,
    field("Delimiter", select("delimiter", [[",", "comma ,"], [";", "semicolon ;"], ["tab", "tab"]], ",")),
    field("Decimal mark", select("decimal", [[".", "point ."], [",", "comma ,"]], ".")),
    field("If the name exists", select("new_version", [["false", "refuse"], ["true", "add a new version"]], "false")),
    field("CSV file", file),
    field("CSV text", textarea("csv", "", { style: "min-height:160px", placeholder: "angle_deg,opening_torque_nm,closing_torque_nm\n0,5000,5000\n…" }), "header angle_deg,opening_torque_nm,closing_torque_nm"),
    previewFigure(plotEl, caption),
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
      const p = await api(`/profiles/import${qs({ name: form.name.value, description: form.description.value, valve_type: form.valve_type.value, delimiter: form.delimiter.value === "tab" ? "tab" : form.delimiter.value, decimal: form.decimal.value, new_version: form.new_version.value })}`,
        { method: "POST", body: form.csv.value, headers: { "Content-Type": "text/csv" } });
      navigate(`/profiles/${p.id}`);
    } catch (err) {
      if (err.status === 409 && err.detail.some((d) => d.type === "duplicate")) {
        const words = await duplicateName(form.name.value.trim());
        showFieldErrors(form, null, { extra: { name: ["already exists"] } });
        form.querySelector(".field-error[data-field=name]").replaceChildren(words, " Or set “If the name exists” to “add a new version”.");
        banner("That name is taken: see the message next to it.");
        return;
      }
      if (err.status !== 422) { banner(err.message); return; }
      // each problem once (the same angle error is found for the opening and the closing
      // curve, which share the angle column), at its row; the rest at its field
      const byLine = {}; const other = [];
      for (const d of err.detail) {
        const msg = wordsOf(d).replace(/^line \d+, column [^:]+: /, "");
        if (d.line) { const l = (byLine[d.line] ||= []); const m = d.column ? `${d.column}: ${msg}` : msg; if (!l.includes(m)) l.push(m); } else other.push(d);
      }
      showRows(parsed().rows, byLine);
      const query = other.filter((d) => d.loc && d.loc[0] === "query");
      const rest = [...new Set(other.filter((d) => !query.includes(d)).map(wordsOf))];
      showFieldErrors(form, { detail: query }, { extra: rest.length ? { csv: rest } : {} });
      const rows = Object.keys(byLine).length;
      if (rows) banner(`The CSV has ${rows} row(s) with problems: see the messages next to them${query.length || rest.length ? ", and at the fields marked" : ""}.`);
    }
  });
  put(ctx.main, h("h1", {}, "Import a profile from CSV"), form);
}
