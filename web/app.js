// The console: a hash router over a few pages. No build step; ES modules only.
import { api, flash, h, setCsrf } from "./api.js";
import { loginPage, passwordPage } from "./pages/login.js";
import { plansPage, planPage } from "./pages/plans.js";
import { surveysPage } from "./pages/surveys.js";
import { roundsPage } from "./pages/rounds.js";
import { roundPage } from "./pages/round.js";
import { resetRigs } from "./reset.js";
import { LATCHED_PHASES } from "./wire.js";

export const session = { me: null, rigs: [] };
let cleanup = null;

const routes = [
  [/^#\/login$/, () => loginPage(go)],
  [/^#\/password$/, () => passwordPage(go)],
  [/^#\/plans$/, () => plansPage()],
  [/^#\/plans\/(\d+)$/, (m) => planPage(Number(m[1]))],
  [/^#\/surveys$/, () => surveysPage()],
  [/^#\/rounds$/, () => roundsPage()],
  [/^#\/rounds\/(\d+)$/, (m) => roundPage(Number(m[1]), session)],
];

export function go(hash) {
  if (location.hash === hash) render(); else location.hash = hash;
}

async function whoami() {
  try {
    session.me = await api("GET", "/api/auth/me");
    setCsrf(session.me.csrf_token);
  } catch { session.me = null; }
  const who = document.getElementById("who");
  const nav = document.getElementById("nav");
  who.replaceChildren();
  nav.hidden = !session.me;
  document.getElementById("estop-all").hidden = !(session.me && session.me.role !== "viewer");
  if (session.me) {
    who.append(`${session.me.username} (${session.me.role})`,
      h("button", { onclick: async () => { await api("POST", "/api/auth/logout"); session.me = null; go("#/login"); whoami(); } }, "Log out"));
  }
}

async function render() {
  if (cleanup) { cleanup(); cleanup = null; }
  const main = document.getElementById("main");
  if (!session.me && location.hash !== "#/login") { go("#/login"); return; }
  if (session.me && session.me.must_change_password && location.hash !== "#/password") { go("#/password"); return; }
  const hash = location.hash || "#/rounds";
  for (const [re, page] of routes) {
    const m = hash.match(re);
    if (m) {
      main.replaceChildren(h("p", { class: "muted" }, "Loading…"));
      try {
        const out = await page(m);
        main.replaceChildren(out.el || out);
        cleanup = out.cleanup || null;
      } catch (e) {
        if (e.status === 401) { session.me = null; await whoami(); go("#/login"); return; }
        main.replaceChildren(h("div", { class: "errors" }, e.message));
      }
      return;
    }
  }
  go("#/rounds");
}


function latchedRigs() {
  return session.rigs.filter((r) => r.state && LATCHED_PHASES.includes(r.state.phase));
}

async function pollRigs() {
  if (!session.me || session.me.must_change_password) return;
  try {
    session.rigs = await api("GET", "/api/rigs");
    document.getElementById("reset-all").hidden = !(session.me.role !== "viewer" && latchedRigs().length);
    document.getElementById("rigs").replaceChildren(...session.rigs.map((r) =>
      h("span", { class: `rig ${r.online ? "on" : "off"}`, title: r.online ? "online" : "offline" }, `rig ${r.rig_id}${r.online ? "" : " offline"}`)));
  } catch { /* shown on the next page load */ }
}

document.getElementById("estop-all").addEventListener("click", async () => {
  const rigs = session.rigs.length ? session.rigs : [{ rig_id: "r1" }];
  const results = await Promise.allSettled(rigs.map((r) => api("POST", `/api/rigs/${encodeURIComponent(r.rig_id)}/estop`)));
  const failed = results.filter((r) => r.status === "rejected");
  if (failed.length) flash(`E-stop NOT confirmed by ${failed.length} rig(s): ${failed[0].reason.message}`, true);
  else flash("E-stop sent and confirmed by every rig");
  render();
});

document.getElementById("reset-all").addEventListener("click", async () => {
  if (await resetRigs(latchedRigs().map((r) => r.rig_id))) await pollRigs();
  render();
});

export async function refreshSession() { await whoami(); await pollRigs(); }

window.addEventListener("hashchange", render);
await whoami();
await pollRigs();
setInterval(pollRigs, 2000);
render();
