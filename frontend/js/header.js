// The header: the navigation and who is signed in. loadUser() asks the service who that is;
// main.js (the routes) and the sign-in page both use it, so it lives in neither.
import { api } from "./api.js";
import { h, clear } from "./dom.js";
import { render, navigate } from "./router.js";
import { session } from "./ui.js";
import { timeZone, setTimeZone, zoneChoices, browserZone } from "./time.js";

const NAV = [["/", "rigs", "Rigs & live"], ["/archive", "archive", "Archive"], ["/overview", "overview", "Overview"],
  ["/profiles", "profiles", "Profiles"], ["/devices", "devices", "Devices"], ["/jobs", "jobs", "Jobs"], ["/lots", "lots", "Lots"], ["/campaigns", "campaigns", "Campaigns"]];

export function renderHeader() {
  const nav = clear(document.getElementById("nav"));
  const who = clear(document.getElementById("who"));
  if (!session.user) return;
  nav.append(...NAV.map(([href, section, label]) => h("a", { href, dataset: { section } }, label)));
  // times are shown in this zone, with their offset (time.js)
  const zone = timeZone();
  const tz = h("select", { id: "tz-select", "aria-label": "Time zone of the times shown", title: "times are shown in this time zone" },
    zoneChoices().map((z) => h("option", { value: z, selected: z === zone }, z === browserZone() ? `${z} (this browser)` : z)));
  tz.addEventListener("change", () => { setTimeZone(tz.value); render(); });
  who.append(h("label", { class: "tz", for: "tz-select" }, "Times in"), tz,
    h("span", { id: "who-name" }, session.user.name), h("span", { class: "role", id: "who-role" }, session.user.role),
    h("button", { class: "secondary", id: "signout", onclick: signOut }, "Sign out"));
}

async function signOut() {
  try { await api("/auth/session", { method: "DELETE" }); } catch (e) { /* signed out anyway */ }
  session.user = null;
  renderHeader();
  navigate("/signin");
}

export async function loadUser() {
  // without the readable CSRF cookie there is no session: do not ask (a 401 is noise)
  if (!/(?:^|;\s*)valverig_csrf=/.test(document.cookie)) { session.user = null; renderHeader(); return; }
  try { session.user = await api("/auth/me", { quiet401: true }); } catch { session.user = null; }
  renderHeader();
}
