// Sign-in: a session cookie (HttpOnly) and a CSRF token in a readable cookie; nothing stored by JS.
import { api } from "../api.js";
import { h } from "../dom.js";
import { navigate } from "../router.js";
import { banner, session } from "../ui.js";
import { loadUser } from "../header.js";

// Where to go after signing in. `next` comes from the address bar, so anybody can craft a link
// with it: only a path of this origin is followed, anything else falls back to "/". Browsers
// read "\" as "/" and drop tabs and newlines while parsing a URL, so "/\evil", "/%5Cevil" and
// "/%09/evil" can all turn into "//evil" (another host); the value is therefore also checked
// percent-decoded (until it no longer changes), and finally resolved against our origin.
const UNSAFE = /[\\\u0000-\u001f\u007f-\u009f]/; // a backslash or a control character
const SPACE = /\s/;

function decodedForms(value) {
  const forms = [value];
  for (let i = 0; i < 3; i++) {
    let next;
    try { next = decodeURIComponent(forms[forms.length - 1]); } catch { return null; } // malformed %
    if (next === forms[forms.length - 1]) return forms;
    forms.push(next);
  }
  return null; // still changing after three decodings: nothing we link to looks like that
}

function safeNext(next) {
  if (typeof next !== "string" || SPACE.test(next)) return "/";
  const forms = decodedForms(next);
  if (!forms || forms.some((f) => !f.startsWith("/") || f.startsWith("//") || UNSAFE.test(f))) return "/";
  let url;
  try { url = new URL(next, location.origin); } catch { return "/"; }
  if (url.origin !== location.origin || url.pathname.startsWith("/signin")) return "/";
  return url.pathname + url.search + url.hash;
}

export async function signinPage(ctx) {
  const next = safeNext(ctx.query.get("next"));
  if (session.user) {
    ctx.main.append(h("h1", {}, "Signed in"),
      h("p", {}, "You are signed in as ", h("strong", {}, session.user.name), ` (${session.user.role}).`),
      h("p", {}, h("a", { href: next }, "Continue")));
    return;
  }
  const user = h("input", { id: "username", name: "username", autocomplete: "username", required: true });
  const pass = h("input", { id: "password", name: "password", type: "password", autocomplete: "current-password", required: true });
  const button = h("button", { type: "submit", id: "signin-submit" }, "Sign in");
  const form = h("form", { class: "card", id: "signin-form", style: "max-width: 360px" },
    h("h1", {}, "Sign in to valverig"),
    h("label", { for: "username" }, "User name"), user,
    h("label", { for: "password", style: "margin-top: 8px" }, "Password"), pass,
    h("div", { class: "actions" }, button));
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    button.disabled = true;
    try {
      await api("/auth/session", { method: "POST", body: { username: user.value, password: pass.value }, quiet401: true });
      await loadUser();
      navigate(next, { replace: true });
    } catch (err) {
      banner(err.status === 401 ? "The user name or the password is wrong." : err.message);
      pass.select();
    } finally {
      button.disabled = false;
    }
  });
  ctx.main.append(form);
  user.focus();
}
