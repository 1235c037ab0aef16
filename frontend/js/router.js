// History-API routing: deep-linkable URLs, links handled without page reloads.
import { clear } from "./dom.js";
import { banner } from "./ui.js";

const routes = [];
let cleanups = [];
let renderId = 0;

export function route(pattern, page, opts = {}) { routes.push({ pattern, page, ...opts }); }

export function navigate(url, { replace = false } = {}) {
  if (replace) history.replaceState(null, "", url); else history.pushState(null, "", url);
  render();
}

export function isCurrent(id) { return id === renderId; }

export async function render() {
  for (const fn of cleanups.splice(0)) { try { fn(); } catch (e) { console.warn(e); } }
  const id = ++renderId;
  const main = document.getElementById("main");
  banner(null);
  const path = location.pathname.replace(/\/+$/, "") || "/";
  for (const r of routes) {
    const m = path.match(r.pattern);
    if (!m) continue;
    const ctx = {
      main: clear(main), params: m.slice(1), query: new URLSearchParams(location.search),
      onCleanup: (fn) => cleanups.push(fn), alive: () => id === renderId,
    };
    document.querySelectorAll("#nav a").forEach((a) => {
      const on = a.dataset.section === r.section;
      a.classList.toggle("active", on);
      if (on) a.setAttribute("aria-current", "page"); else a.removeAttribute("aria-current");
    });
    // data-ready: the page has drawn what it loaded (tests and assistive technology wait
    // for it; aria-busy says the page is still loading)
    delete main.dataset.ready;
    main.setAttribute("aria-busy", "true");
    try { await r.page(ctx); } catch (err) {
      if (id === renderId) { console.warn(err); banner(err.message || String(err)); }
    } finally {
      if (id === renderId) { main.removeAttribute("aria-busy"); main.dataset.ready = "1"; }
    }
    return;
  }
  clear(main).append("This page does not exist.");
  main.removeAttribute("aria-busy"); main.dataset.ready = "1";
}

document.addEventListener("click", (e) => {
  if (e.defaultPrevented || e.button !== 0 || e.metaKey || e.ctrlKey || e.shiftKey || e.altKey) return;
  const a = e.target.closest("a[href]");
  if (!a || a.target || a.hasAttribute("download") || a.origin !== location.origin) return;
  if (a.getAttribute("href").startsWith("#")) {
    // an anchor of this page (the skip link): move the focus there, no navigation
    const target = document.getElementById(a.getAttribute("href").slice(1));
    if (target) { e.preventDefault(); target.focus(); target.scrollIntoView(); }
    return;
  }
  if (a.pathname.startsWith("/api/") || a.pathname.startsWith("/docs")) return;
  e.preventDefault();
  navigate(a.pathname + a.search);
});
window.addEventListener("popstate", render);
