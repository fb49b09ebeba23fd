// Users, for an admin: add (a one-time password, shown once), change a role, disable or enable,
// reset a password (a new one-time password; the user chooses their own at the next login).
import { api, flash, h, problemList } from "../api.js";

const ROLES = ["viewer", "operator", "admin"];

export async function usersPage(session) {
  const el = h("div", { id: "users-page" });
  const shown = h("div", { id: "one-time", role: "status" });

  function showOneTime(u) {
    shown.replaceChildren(h("section", { class: "card notice" },
      h("strong", {}, `One-time password for ${u.username}: `), h("code", { id: "one-time-password" }, u.one_time_password),
      h("p", { class: "muted" }, "Shown once. Hand it over yourself; they choose their own password when they log in with it.")));
  }

  async function draw() {
    const users = await api("GET", "/api/auth/users");
    const err = h("div");
    const name = h("input", { name: "new-username", required: true, maxlength: 64, pattern: "[A-Za-z0-9_\\-]+", title: "letters, digits, '-' or '_'" });
    const role = h("select", { name: "new-role" }, ROLES.map((r) => h("option", { value: r, selected: r === "operator" }, r)));
    const form = h("form", { id: "add-user", onsubmit: async (e) => {
      e.preventDefault(); err.replaceChildren();
      try {
        const u = await api("POST", "/api/auth/users", { username: name.value, role: role.value });
        flash(`user ${u.username} added (${u.role})`);
        await draw(); showOneTime(u);
      } catch (x) { err.replaceChildren(problemList(x)); }
    } }, h("label", {}, "User name ", name), h("label", {}, " role ", role), err, h("button", { class: "primary", type: "submit" }, "Add user"));

    const change = (u, body, what) => async () => {
      try { await api("PATCH", `/api/auth/users/${encodeURIComponent(u.username)}`, body); flash(`${u.username}: ${what}`); }
      catch (x) { flash(x.message, true); }
      if (u.username === session.me.username) { window.dispatchEvent(new HashChangeEvent("hashchange")); return; }
      await draw();
    };
    const rows = users.map((u) => {
      const me = u.username === session.me.username;
      const roleSel = h("select", { "aria-label": `role of ${u.username}`, onchange: (e) => {
        if (me && !confirm("Change your own role? You are logged out.")) { e.target.value = u.role; return; }
        change(u, { role: e.target.value }, `role ${e.target.value}`)();
      } }, ROLES.map((r) => h("option", { value: r, selected: r === u.role }, r)));
      return h("tr", { "data-user": u.username, class: u.disabled ? "disabled" : "" },
        h("td", {}, u.username, me ? h("span", { class: "muted" }, " (you)") : null),
        h("td", {}, roleSel),
        h("td", { class: u.disabled ? "bad" : "" }, u.disabled ? "disabled" : "enabled"),
        h("td", {}, u.must_change_password ? "at next login" : ""),
        h("td", {}, u.created_at ? new Date(u.created_at).toLocaleString() : ""),
        // yourself: neither disabled nor reset here (you would be locked out): another admin can
        me ? h("td", {}, h("a", { href: "#/password" }, "change your password")) : h("td", { class: "actions" },
          h("button", { class: "toggle", onclick: () => confirm(`${u.disabled ? "Enable" : "Disable"} ${u.username}?${u.disabled ? "" : " Every session of theirs ends now."}`) && change(u, { disabled: !u.disabled }, u.disabled ? "enabled" : "disabled")() }, u.disabled ? "Enable" : "Disable"),
          h("button", { class: "reset-password", onclick: async () => {
            if (!confirm(`Reset the password of ${u.username}? Their sessions end; they log in with a one-time password you hand over.`)) return;
            try { const r = await api("POST", `/api/auth/users/${encodeURIComponent(u.username)}/reset-password`); await draw(); showOneTime(r); }
            catch (x) { flash(x.message, true); }
          } }, "Reset password")));
    });
    el.replaceChildren(h("h1", {}, "Users"), shown,
      h("section", { class: "card" }, h("h2", {}, "Add a user"), form),
      h("section", { class: "card" }, h("h2", {}, "Users"), h("table", { id: "users" },
        h("thead", {}, h("tr", {}, ["user", "role", "status", "password change", "added", ""].map((t) => h("th", {}, t)))),
        h("tbody", {}, rows))));
  }
  await draw();
  return el;
}
