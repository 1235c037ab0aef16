// Devices under test (units, each a serial of a device model): list (of one model with
// ?model=ID), create, edit; a unit is of a chosen model, or of the model that has the type
// fields typed (every field of the API, simulation parameters as JSON).
import { api, all, qs } from "../api.js";
import { h, put, fmtNum, table } from "../dom.js";
import { navigate } from "../router.js";
import { can, banner, field, input, textarea, select, showFieldErrors, clearFieldErrors, parseJsonFields } from "../ui.js";

// how the service compares serials (db/devices.serial_key): case and Unicode compatibility
// forms ignored, so "abc-1" and "ABC-1" are one serial
const serialKey = (s) => s.trim().normalize("NFKC").toLowerCase().normalize("NFKC");

// the device other than `self` that already has this serial, if any
async function serialTaken(serial, self) {
  if (!serial.trim()) return null;
  try {
    const key = serialKey(serial);
    return (await all("/devices", { include_retired: true })).find((d) => d.id !== self && serialKey(d.serial) === key) || null;
  } catch { return null; }
}

export async function devicesPage(ctx) {
  const retired = ctx.query.get("retired") === "1";
  const model = ctx.query.get("model");
  const items = await all("/devices", { include_retired: retired, ...(model ? { device_model_id: model } : {}) });
  if (!ctx.alive()) return;
  put(ctx.main, h("h1", {}, model ? `Devices of model ${items[0]?.model ?? model}` : "Devices"),
    h("div", { class: "actions" }, can("technician") ? h("a", { class: "button", href: "/devices/new", id: "new-device" }, "New device") : null,
      h("a", { href: `/devices${qs({ retired: retired ? "" : "1" })}` }, retired ? "hide retired" : "show retired")),
    table(["serial", "model", "manufacturer", "actuator", "rated [N·m]", "max allowable [N·m]", "supply [bar]", "simulated"], items.map((d) => h("tr", {},
      h("td", {}, h("a", { href: `/devices/${d.id}` }, d.serial), d.retired ? " (retired)" : ""), h("td", {}, h("a", { href: `/devices${qs({ model: d.device_model_id })}` }, d.model)), h("td", {}, d.manufacturer),
      h("td", {}, d.actuator_type), h("td", { class: "num" }, fmtNum(d.rated_torque_nm)), h("td", { class: "num" }, fmtNum(d.max_allowable_torque_nm)),
      h("td", { class: "num" }, fmtNum(d.supply_pressure_bar)), h("td", {}, d.simulation ? "yes" : "no"))), { id: "devices" }));
}

const NUMBERS = ["rated_torque_nm", "max_allowable_torque_nm", "supply_pressure_bar"];

export async function deviceFormPage(ctx) {
  const [dev, models] = await Promise.all([ctx.params[0] ? api(`/devices/${ctx.params[0]}`) : null, all("/device-models")]);
  if (!ctx.alive()) return;
  const writable = can("technician");
  const ro = { disabled: !writable };
  const form = h("form", { class: "grid card", id: "device-form" },
    field("Serial", input("serial", dev?.serial, { required: true, ...ro })),
    field("Device model", select("device_model_id", [["", "the model with the type fields below (or a new one)"], ...models.map((m) => [m.id, `${m.model} (${m.manufacturer}), ${m.units} units`])], "", ro),
      dev ? `now: ${dev.model} (model ${dev.device_model_id})` : "a unit of a model; the fields below are the model's"),
    field("Model", input("model", dev?.model, { required: true, ...ro })),
    field("Manufacturer", input("manufacturer", dev?.manufacturer, { required: true, ...ro })),
    field("Actuator type", input("actuator_type", dev?.actuator_type ?? "scotch_yoke", { required: true, ...ro }), "scotch_yoke, rack_and_pinion, electric"),
    field("Rated torque", input("rated_torque_nm", dev?.rated_torque_nm, { type: "number", step: "any", ...ro }), "N·m"),
    field("Maximum allowable torque", input("max_allowable_torque_nm", dev?.max_allowable_torque_nm, { type: "number", step: "any", ...ro }), "N·m"),
    field("Supply pressure", input("supply_pressure_bar", dev?.supply_pressure_bar, { type: "number", step: "any", ...ro }), "bar"),
    field("Description", textarea("description", dev?.description, { style: "min-height:50px", ...ro })),
    field("Simulation parameters (PositionerParameters, JSON)", textarea("simulation", dev?.simulation ? JSON.stringify(dev.simulation, null, 2) : "", { style: "min-height:200px", ...ro }), "empty: none; missing keys take the defaults"),
    writable ? h("div", { class: "wide actions" }, h("button", { type: "submit", id: "device-save" }, dev ? "Save" : "Create"),
      dev ? h("button", { type: "button", class: "secondary", onclick: retire }, dev.retired ? "Restore" : "Retire") : null,
      h("a", { href: "/devices" }, "Cancel")) : null);
  form.addEventListener("submit", async (e) => {
    e.preventDefault(); clearFieldErrors(form);
    let body = {};
    for (const n of ["serial", "model", "manufacturer", "actuator_type", "description"]) body[n] = form[n].value;
    for (const n of NUMBERS) body[n] = form[n].value === "" ? null : Number(form[n].value);
    const { values, errors } = parseJsonFields(form, ["simulation"], { optional: ["simulation"] });
    body.simulation = values.simulation ?? null;
    // a chosen model: the unit is of it, the type fields are its own
    if (form.device_model_id.value) body = { serial: body.serial, device_model_id: Number(form.device_model_id.value) };
    // every problem at once: the service checks a duplicate serial only once the rest is
    // valid, so the page asks too, beside the request
    const taken = await serialTaken(body.serial, dev?.id);
    const extra = { ...errors };
    if (taken) extra.serial = [`device ${taken.id} already has the serial “${taken.serial}” (serials are compared ignoring case)`];
    if (errors.simulation) { showFieldErrors(form, null, { extra }); return; }
    try {
      const d = dev ? await api(`/devices/${dev.id}`, { method: "PUT", body, headers: { "If-Match": `"${dev.revision}"` } })
        : await api("/devices", { method: "POST", body });
      navigate(`/devices/${d.id}`);
      banner(`Device ${d.serial} saved.`, "info");
    } catch (err) {
      if (err.status === 422 || (err.status === 409 && err.detail.some((x) => x.type === "duplicate"))) {
        showFieldErrors(form, err, { extra: err.status === 409 ? {} : extra });
      } else banner(err.message);
    }
  });
  async function retire() {
    try { await api(`/devices/${dev.id}/retire`, { method: "POST", body: { retired: !dev.retired } }); navigate(location.pathname, { replace: true }); } catch (err) { banner(err.message); }
  }
  put(ctx.main, h("h1", {}, dev ? `Device ${dev.serial}` : "New device"), form,
    dev ? h("p", {}, h("a", { href: `/devices/${dev.id}/history`, id: "device-history" }, "History and signature of this unit"), " · ",
      h("a", { href: `/archive${qs({ device: dev.id })}` }, "Runs of this device")) : null);
}
