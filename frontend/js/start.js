// The start-of-run dialog (issue 17, item 6): a modal <dialog> (focus kept inside, Escape
// cancels, the focus goes back where it was) that names the job, the device model, the rig
// (a choice when there are several), the rig's pressure limit and the expected duration, with
// the serial field focused: a barcode scanner types the serial and sends Enter, which starts
// the hydraulics (the default button). A refusal of the serial (another model's unit, an
// unknown serial, none given) is shown at the serial field and the dialog stays open, nothing
// queued; any other refusal closes it and goes to the banner.
import { api } from "./api.js";
import { h, fmtDuration, fmtNum, dl } from "./dom.js";
import { banner } from "./ui.js";
import { wordsOf } from "./errors.js";

let uid = 0;

// the messages of a refusal that are about the serial (loc ending with "serial")
export function serialMessages(err) {
  return (err.detail || []).filter((d) => Array.isArray(d.loc) && d.loc[d.loc.length - 1] === "serial").map(wordsOf);
}

// Resolves the queued run, or null (cancelled, or refused for another reason than the serial).
// job: the job JSON; model: its device model (or null); pinned: the job's pinned unit (or
// null); rigs: GET /rigs; rig: the rig chosen first; serial: the serial prefilled;
// extra(): more of the request's body (the checks' overrides).
export function startRunDialog({ job, model, pinned = null, rigs, rig, serial = "", extra = () => ({}), profile = null }) {
  return new Promise((resolve) => {
    const n = ++uid;
    const opener = document.activeElement;
    const modelText = model ? model.model : `device model ${job.device_model_id}`;
    const title = h("h2", { id: "confirm-title" });
    const serialIn = h("input", { id: "start-serial", name: "serial", autocomplete: "off", spellcheck: "false", maxlength: 100,
      value: serial ?? "", "aria-describedby": `start-serial-hint-${n}`,
      placeholder: pinned ? `${pinned.serial} (the job's unit)` : "scan or type the serial", "aria-required": pinned ? null : "true" });
    const serialErr = h("div", { class: "field-error", id: `start-serial-error-${n}`, "data-field": "serial", role: "alert", hidden: true });
    const hint = h("span", { class: "hint", id: `start-serial-hint-${n}` }, pinned
      ? ` (empty: the job's unit ${pinned.serial}; Enter starts)` : " (Enter starts)");
    const chosen = rigs.find((r) => r.name === rig) || rigs.find((r) => r.status === "idle") || rigs[0];
    const rigSel = rigs.length > 1
      ? h("select", { id: "start-rig", name: "rig", "aria-label": "Rig" }, rigs.map((r) => h("option", { value: r.name, selected: r === chosen },
        `${r.name} (${r.status}${r.simulated ? ", simulated" : ""})`)))
      : null;
    const rigName = () => (rigSel ? rigSel.value : chosen?.name);
    const limit = h("span", { id: "start-pressure-limit" });
    const rigStatus = h("span", { id: "start-rig-name" });
    const describe = () => {
      const r = rigs.find((x) => x.name === rigName());
      title.textContent = `Start a run on ${rigName()}?`;
      limit.textContent = r && r.pressure_limit_bar != null ? `${fmtNum(r.pressure_limit_bar)} bar` : "–";
      rigStatus.textContent = r ? `${r.name} (${r.status}${r.simulated ? ", simulated" : ""})` : String(rigName() ?? "–");
    };
    if (rigSel) rigSel.addEventListener("change", describe);
    describe();
    const ok = h("button", { type: "submit", id: "confirm-ok" }, "Start the hydraulics");
    const no = h("button", { type: "button", id: "confirm-cancel", class: "secondary" }, "Back");
    const form = h("form", { id: "start-form", novalidate: true },
      title,
      h("p", { id: `start-warning-${n}` }, h("strong", {}, "The hydraulics will be pressurised and the valve will move."),
        " Make sure the guard door is closed and nobody is at the rig."),
      dl([["job", h("span", { id: "start-job" }, job.name)],
        profile ? ["profile", `${profile.name} v${profile.version}`] : null,
        ["device model", h("span", { id: "start-model" }, modelText)],
        ["rig", rigSel ? rigSel : rigStatus],
        ["pressure limit", limit],
        ["expected duration", h("span", { id: "start-duration" }, fmtDuration(job.sequence_duration_s))]].filter(Boolean)),
      h("div", { class: "start-serial" },
        h("label", { for: "start-serial" }, "Serial of the unit under test", hint), serialIn, serialErr),
      h("div", { class: "actions" }, ok, no));
    const dlg = h("dialog", { id: "confirm-dialog", class: "start-dialog", "aria-labelledby": "confirm-title", "aria-describedby": `start-warning-${n}`, dataset: { job: job.id } }, form);
    let done = false;
    const finish = (v) => {
      if (done) return;
      done = true;
      if (dlg.open) dlg.close();
      dlg.remove();
      if (opener && opener.isConnected && typeof opener.focus === "function") opener.focus();
      resolve(v);
    };
    const showSerialError = (msgs) => {
      serialErr.textContent = msgs.join("; ");
      serialErr.hidden = false;
      serialIn.classList.add("invalid");
      serialIn.setAttribute("aria-invalid", "true");
      serialIn.setAttribute("aria-describedby", `${serialErr.id} start-serial-hint-${n}`);
      serialIn.focus();
      serialIn.select();
    };
    const clearSerialError = () => {
      serialErr.hidden = true; serialErr.textContent = "";
      serialIn.classList.remove("invalid"); serialIn.removeAttribute("aria-invalid");
      serialIn.setAttribute("aria-describedby", `start-serial-hint-${n}`);
    };
    serialIn.addEventListener("input", clearSerialError);
    no.addEventListener("click", () => finish(null));
    dlg.addEventListener("cancel", (e) => { e.preventDefault(); if (!ok.disabled) finish(null); });
    form.addEventListener("submit", async (e) => {
      e.preventDefault();
      if (ok.disabled) return;
      const typed = serialIn.value.trim();
      if (!typed && !pinned) { showSerialError(["Scan or type the serial of the unit under test: the job pins no unit."]); return; }
      clearSerialError();
      ok.disabled = true; no.disabled = true;
      dlg.setAttribute("aria-busy", "true");
      const body = { rig: rigName(), ...extra() };
      if (typed) body.serial = typed;
      try {
        const run = await api(`/jobs/${job.id}/runs`, { method: "POST", body });
        finish(run);
      } catch (err) {
        ok.disabled = false; no.disabled = false;
        dlg.removeAttribute("aria-busy");
        const msgs = err.status === 422 ? serialMessages(err) : [];
        if (msgs.length) { showSerialError(msgs); return; }
        finish(null);
        banner(err.message);
      }
    });
    document.body.append(dlg);
    dlg.showModal();
    serialIn.focus();
    serialIn.select();
  });
}
