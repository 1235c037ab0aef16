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
    document.querySelectorAll("#nav a").forEach((a) => a.classList.toggle("active", a.dataset.section === r.section));
    try { await r.page(ctx); } catch (err) {
      if (id === renderId) { console.warn(err); banner(err.message || String(err)); }
    }
    return;
  }
  clear(main).append("This page does not exist.");
}

document.addEventListener("click", (e) => {
  if (e.defaultPrevented || e.button !== 0 || e.metaKey || e.ctrlKey || e.shiftKey || e.altKey) return;
  const a = e.target.closest("a[href]");
  if (!a || a.target || a.hasAttribute("download") || a.origin !== location.origin) return;
  if (a.pathname.startsWith("/api/") || a.pathname.startsWith("/docs")) return;
  e.preventDefault();
  navigate(a.pathname + a.search);
});
window.addEventListener("popstate", render);
