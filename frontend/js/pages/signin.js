// Sign-in: a session cookie (HttpOnly) and a CSRF token in a readable cookie; nothing stored by JS.
import { api } from "../api.js";
import { h } from "../dom.js";
import { navigate } from "../router.js";
import { banner, session } from "../ui.js";
import { loadUser } from "../main.js";

function safeNext(next) {
  return next && next.startsWith("/") && !next.startsWith("//") && !next.startsWith("/signin") ? next : "/";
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
