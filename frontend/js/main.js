// Entry point: the routes and the end of a session (the header, who is signed in: header.js).
import { onUnauthorized } from "./api.js";
import { route, render, navigate } from "./router.js";
import { session, banner } from "./ui.js";
import { loadUser, renderHeader } from "./header.js";
import { signinPage } from "./pages/signin.js";
import { rigsPage, rigFormPage } from "./pages/rigs.js";
import { runPage } from "./pages/run.js";
import { archivePage } from "./pages/archive.js";
import { overviewPage } from "./pages/overview.js";
import { profilesPage, profilePage } from "./pages/profiles.js";
import { profileFormPage, profileImportPage } from "./pages/profile_form.js";
import { devicesPage, deviceFormPage } from "./pages/devices.js";
import { unitPage } from "./pages/unit.js";
import { jobsPage, jobPage, jobFormPage } from "./pages/jobs.js";
import { campaignsPage, campaignPage } from "./pages/campaigns.js";
import { lotsPage, lotPage } from "./pages/lots.js";

function requireSignIn(page) {
  return async (ctx) => {
    if (!session.user) {
      navigate(`/signin?next=${encodeURIComponent(location.pathname + location.search)}`, { replace: true });
      return;
    }
    return page(ctx);
  };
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
route(/^\/devices\/(\d+)\/history$/, requireSignIn(unitPage), { section: "devices" });
route(/^\/jobs$/, requireSignIn(jobsPage), { section: "jobs" });
route(/^\/jobs\/new$/, requireSignIn(jobFormPage), { section: "jobs" });
route(/^\/jobs\/(\d+)$/, requireSignIn(jobPage), { section: "jobs" });
route(/^\/jobs\/(\d+)\/edit$/, requireSignIn(jobFormPage), { section: "jobs" });
route(/^\/lots$/, requireSignIn(lotsPage), { section: "lots" });
route(/^\/lots\/(\d+)$/, requireSignIn(lotPage), { section: "lots" });
route(/^\/campaigns$/, requireSignIn(campaignsPage), { section: "campaigns" });
route(/^\/campaigns\/(\d+)$/, requireSignIn(campaignPage), { section: "campaigns" });

loadUser().then(render);
