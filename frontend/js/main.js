// Entry point: who is signed in, the navigation, the routes.
import { api, onUnauthorized } from "./api.js";
import { h, clear } from "./dom.js";
import { route, render, navigate } from "./router.js";
import { session, banner } from "./ui.js";
import { timeZone, setTimeZone, zoneChoices, browserZone } from "./time.js";
import { signinPage } from "./pages/signin.js";
import { rigsPage, rigFormPage } from "./pages/rigs.js";
import { runPage } from "./pages/run.js";
import { archivePage } from "./pages/archive.js";
import { overviewPage } from "./pages/overview.js";
import { profilesPage, profilePage } from "./pages/profiles.js";
import { profileFormPage, profileImportPage } from "./pages/profile_form.js";
import { devicesPage, deviceFormPage } from "./pages/devices.js";
import { jobsPage, jobPage, jobFormPage } from "./pages/jobs.js";
import { campaignsPage, campaignPage } from "./pages/campaigns.js";

const NAV = [["/", "rigs", "Rigs & live"], ["/archive", "archive", "Archive"], ["/overview", "overview", "Overview"],
  ["/profiles", "profiles", "Profiles"], ["/devices", "devices", "Devices"], ["/jobs", "jobs", "Jobs"], ["/campaigns", "campaigns", "Campaigns"]];

function requireSignIn(page) {
  return async (ctx) => {
    if (!session.user) {
      navigate(`/signin?next=${encodeURIComponent(location.pathname + location.search)}`, { replace: true });
      return;
    }
    return page(ctx);
  };
}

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

onUnauthorized(() => {
  if (!session.user) return;
  session.user = null;
  renderHeader();
  navigate(`/signin?next=${encodeURIComponent(location.pathname + location.search)}`, { replace: true });
  banner("Your session has ended. Please sign in again.");
});

route(/^\/signin$/, signinPage);
route(/^\/$/, requireSignIn(rigsPage), { section: "rigs" });
route(/^\/rigs\/new$/, requireSignIn(rigFormPage), { section: "rigs" });
route(/^\/rigs\/([^/]+)\/edit$/, requireSignIn(rigFormPage), { section: "rigs" });
route(/^\/runs\/(\d+)$/, requireSignIn(runPage), { section: "archive" });
route(/^\/archive$/, requireSignIn(archivePage), { section: "archive" });
route(/^\/overview$/, requireSignIn(overviewPage), { section: "overview" });
route(/^\/profiles$/, requireSignIn(profilesPage), { section: "profiles" });
route(/^\/profiles\/new$/, requireSignIn(profileFormPage), { section: "profiles" });
route(/^\/profiles\/import$/, requireSignIn(profileImportPage), { section: "profiles" });
route(/^\/profiles\/(\d+)$/, requireSignIn(profilePage), { section: "profiles" });
route(/^\/profiles\/(\d+)\/edit$/, requireSignIn(profileFormPage), { section: "profiles" });
route(/^\/devices$/, requireSignIn(devicesPage), { section: "devices" });
route(/^\/devices\/new$/, requireSignIn(deviceFormPage), { section: "devices" });
route(/^\/devices\/(\d+)$/, requireSignIn(deviceFormPage), { section: "devices" });
route(/^\/jobs$/, requireSignIn(jobsPage), { section: "jobs" });
route(/^\/jobs\/new$/, requireSignIn(jobFormPage), { section: "jobs" });
route(/^\/jobs\/(\d+)$/, requireSignIn(jobPage), { section: "jobs" });
route(/^\/jobs\/(\d+)\/edit$/, requireSignIn(jobFormPage), { section: "jobs" });
route(/^\/campaigns$/, requireSignIn(campaignsPage), { section: "campaigns" });
route(/^\/campaigns\/(\d+)$/, requireSignIn(campaignPage), { section: "campaigns" });

loadUser().then(render);
