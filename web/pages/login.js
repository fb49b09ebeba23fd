import { api, h, problemList, setCsrf } from "../api.js";

export function loginPage(go) {
  const err = h("div");
  const user = h("input", { type: "text", name: "username", autocomplete: "username", required: true, autofocus: true });
  const pass = h("input", { type: "password", name: "password", autocomplete: "current-password", required: true });
  const form = h("form", {
    onsubmit: async (e) => {
      e.preventDefault();
      err.replaceChildren();
      try {
        const me = await api("POST", "/api/auth/login", { username: user.value, password: pass.value });
        setCsrf(me.csrf_token);
        location.hash = me.must_change_password ? "#/password" : "#/rounds";
        location.reload();
      } catch (x) { err.replaceChildren(problemList(x)); }
    },
  },
  h("label", {}, "User name", user), h("label", {}, "Password", pass), err,
  h("button", { class: "primary", type: "submit" }, "Log in"));
  return h("section", { class: "card" }, h("h1", {}, "Log in"),
    h("p", { class: "muted" }, "The first start of the server printed the admin's one-time password."), form);
}

export function passwordPage(go) {
  const err = h("div");
  const old = h("input", { type: "password", name: "old_password", autocomplete: "current-password", required: true });
  const neu = h("input", { type: "password", name: "new_password", autocomplete: "new-password", minlength: 10, required: true });
  const form = h("form", {
    onsubmit: async (e) => {
      e.preventDefault();
      err.replaceChildren();
      try {
        // every session of ours ended; the answer carries the new one
        const me = await api("POST", "/api/auth/password", { old_password: old.value, new_password: neu.value });
        setCsrf(me.csrf_token);
        location.hash = "#/rounds";
        location.reload();
      } catch (x) { err.replaceChildren(problemList(x)); }
    },
  },
  h("label", {}, "Current (one-time) password", old), h("label", {}, "New password (at least 10 characters)", neu), err,
  h("button", { class: "primary", type: "submit" }, "Change password"));
  return h("section", { class: "card" }, h("h1", {}, "Choose your password"), form);
}
