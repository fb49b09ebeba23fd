// The console: a hash router over a few pages. No build step; ES modules only.
import { api, flash, h, setCsrf } from "./api.js";
import { loginPage, passwordPage } from "./pages/login.js";
import { plansPage, planPage } from "./pages/plans.js";
import { surveysPage } from "./pages/surveys.js";
import { roundsPage } from "./pages/rounds.js";
import { roundPage } from "./pages/round.js";
import { usersPage } from "./pages/users.js";
import { resetRigs } from "./reset.js";
import { LATCHED_PHASES, PHASE } from "./wire.js";

export const session = { me: null, rigs: [] };
let cleanup = null;
// The page's own refresh of its data in place, when it has one (the round page: redrawing it
// would reload its 3D view).
let refreshPage = null;

const routes = [
  [/^#\/login$/, () => loginPage(go)],
  [/^#\/password$/, () => passwordPage(go)],
  [/^#\/plans$/, () => plansPage(session)],
  [/^#\/plans\/(\d+)$/, (m) => planPage(Number(m[1]))],
  [/^#\/surveys$/, () => surveysPage(session)],
  [/^#\/rounds$/, () => roundsPage(session)],
  [/^#\/rounds\/(\d+)$/, (m) => roundPage(Number(m[1]), session)],
  [/^#\/users$/, () => usersPage(session)],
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
  document.getElementById("nav-users").hidden = !(session.me && session.me.role === "admin");
  document.getElementById("estop-all").hidden = !(session.me && session.me.role !== "viewer");
  if (session.me) {
    who.append(`${session.me.username} (${session.me.role})`,
      h("button", { onclick: async () => { await api("POST", "/api/auth/logout"); session.me = null; go("#/login"); whoami(); } }, "Log out"));
  }
}

// One page at a time: a render that a newer one overtook (a quick hash change while its page
// was loading) throws its page away, and closes what it opened (its live socket), unseen.
let rendering = 0;
async function render() {
  const mine = ++rendering;
  if (cleanup) { cleanup(); cleanup = null; }
  refreshPage = null;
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
        if (mine !== rendering) { if (out.cleanup) out.cleanup(); return; }
        main.replaceChildren(out.el || out);
        cleanup = out.cleanup || null;
        refreshPage = out.refresh || null;
      } catch (e) {
        if (mine !== rendering) return;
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

// State at a glance: every POLL_S the rigs' states; an answer later than POLL_TIMEOUT_S (or
// none) is a lost connection, shown in the alarm banner at once (within 2 s of the loss while
// answers come within 0.5 s; within 5 s at most, once they are slower), and
// the console tries again with a backoff (1, 2, 4, 8 s) and redraws the page when it is back.
// A server that answers, but later than POLL_TIMEOUT_S (a slow link, a loaded machine), is not
// lost for ever: each retry waits as long as its backoff, and once back the polls wait twice
// the last answer's time, both at most SLOW_TIMEOUT_MAX_S, while the banner says how old what
// you see may be. (Waiting 1 s each time, a link slower than that never came back.)
const POLL_S = 1.0, POLL_TIMEOUT_S = 1.0, BACKOFF_MAX_S = 8, REDRAW_AFTER_S = 3;
const SLOW_TIMEOUT_MAX_S = 4;
const connection = { lostAt: null, failures: 0, retryS: 0, answerS: 0 };

function pollTimeoutS() {
  const wanted = connection.lostAt ? connection.retryS : 2 * connection.answerS;
  return Math.min(SLOW_TIMEOUT_MAX_S, Math.max(POLL_TIMEOUT_S, wanted));
}

function rigAlarm(r) {
  if (!r.online) return { level: "bad", text: `rig ${r.rig_id} OFFLINE: no word from its controller` };
  const st = r.state;
  if (!st) return null;
  const why = st.faults && st.faults.length ? `: ${st.faults.join("; ")}` : "";
  if (st.phase === "ESTOP") return { level: "bad", text: `rig ${r.rig_id} E-STOP${why}` };
  if (st.phase === "FAULT") return { level: "bad", text: `rig ${r.rig_id} FAULT${why}` };
  if (!st.machine_ok) return { level: "bad", text: `rig ${r.rig_id} machine not ready (e-stop pressed, manual mode or no CAN feedback)${why}` };
  if (st.phase === "PAUSED") return { level: "warn", text: `rig ${r.rig_id} PAUSED${why}` };
  if (st.phase === PHASE.CALIBRATING) return { level: "warn", text: `rig ${r.rig_id} CALIBRATING: the boom moves through its calibration poses, no round open (its E-STOP stops it)` };
  return null;
}

function drawAlarm() {
  const banner = document.getElementById("alarm");
  const items = [];
  if (connection.lostAt) {
    items.push({ level: "bad", text: `connection to the server LOST since ${connection.lostAt.toLocaleTimeString()}: what you see may be stale; retrying${connection.retryS ? ` every ${connection.retryS} s` : ""}` });
  } else if (connection.answerS > POLL_TIMEOUT_S) {
    items.push({ level: "warn", text: `the server is slow to answer (${connection.answerS.toFixed(1)} s): what you see may be that old` });
  }
  if (session.me) for (const r of session.rigs) { const a = rigAlarm(r); if (a) items.push(a); }
  banner.hidden = !items.length;
  banner.className = items.some((i) => i.level === "bad") ? "bad" : "warn";
  banner.replaceChildren(...items.map((i) => h("div", { class: `alarm-item ${i.level}` }, i.text)));
}

function drawRigs() {
  document.getElementById("reset-all").hidden = !(session.me && session.me.role !== "viewer" && latchedRigs().length);
  const stale = connection.lostAt !== null;  // what the server said last: not now
  document.getElementById("rigs").replaceChildren(...session.rigs.map((r) => {
    const phase = r.online ? (r.state ? r.state.phase : "no state") : "offline";
    if (stale) return h("span", { class: "rig stale", title: "the connection to the server is lost" }, `rig ${r.rig_id} unknown (last: ${phase})`);
    // the phase by colour, and its name drawn by the style sheet (data-phase), the text as before
    return h("span", { class: `rig ${r.online ? "on" : "off"} phase-${phase.replace(" ", "-")}`, "data-phase": r.online ? phase : null, title: `rig ${r.rig_id}: ${phase}` }, `rig ${r.rig_id}${r.online ? "" : " offline"}`);
  }));
}

async function pollRigs() {
  if (!session.me || session.me.must_change_password) return;
  const abort = new AbortController();
  const timer = setTimeout(() => abort.abort(), pollTimeoutS() * 1000);
  const asked = performance.now();
  try {
    session.rigs = await api("GET", "/api/rigs", undefined, { signal: abort.signal });
    connection.answerS = (performance.now() - asked) / 1000;
    window.dispatchEvent(new CustomEvent("jumbo-rigs", { detail: session.rigs }));  // pages that follow a rig
    const lostMs = connection.lostAt === null ? 0 : Date.now() - connection.lostAt.getTime();
    connection.lostAt = null; connection.failures = 0; connection.retryS = 0;
    drawRigs(); drawAlarm();
    // Back after a real outage: the page as it is now, not as it was when lost. (A slow answer
    // or two only clears the banner.) The same user on a page that refreshes itself gets its
    // data again in place: a server slow for a few seconds does not reload the 3D view.
    if (lostMs > REDRAW_AFTER_S * 1000) {
      const was = session.me ? `${session.me.username}|${session.me.role}` : null;
      await whoami();
      const same = session.me !== null && `${session.me.username}|${session.me.role}` === was;
      if (same && refreshPage) {
        try { await refreshPage(); } catch { render(); }
      } else render();
    }
  } catch (e) {
    if (e.status === 401) { session.me = null; await whoami(); go("#/login"); return; }
    connection.failures += 1;
    if (!connection.lostAt) connection.lostAt = new Date();
    connection.retryS = Math.min(BACKOFF_MAX_S, 2 ** (connection.failures - 1));
    drawRigs(); drawAlarm();
  } finally { clearTimeout(timer); }
}

async function pollLoop() {
  await pollRigs();
  setTimeout(pollLoop, connection.lostAt ? connection.retryS * 1000 : POLL_S * 1000);
}

// The e-stop's keyboard shortcut: Escape, on every page, whatever has the focus (a stop is
// never wrong; the operator's hand may be on the keyboard, not on the mouse).
document.addEventListener("keydown", (e) => {
  const btn = document.getElementById("estop-all");
  if (e.key === "Escape" && !btn.hidden) { e.preventDefault(); btn.click(); }
});

document.getElementById("estop-all").addEventListener("click", async () => {
  const rigs = session.rigs.length ? session.rigs : [{ rig_id: "r1" }];
  const results = await Promise.allSettled(rigs.map((r) => api("POST", `/api/rigs/${encodeURIComponent(r.rig_id)}/estop`)));
  const failed = results.filter((r) => r.status === "rejected");
  if (failed.length) flash(`E-stop NOT confirmed by ${failed.length} rig(s): ${failed[0].reason.message}`, true);
  else flash("E-stop sent and confirmed by every rig");
  await pollRigs();  // the header and the banner now; the page is never redrawn (blanked) for it
});

document.getElementById("reset-all").addEventListener("click", async () => {
  if (await resetRigs(latchedRigs().map((r) => r.rig_id))) await pollRigs();
});

export async function refreshSession() { await whoami(); await pollRigs(); }

window.addEventListener("hashchange", render);
await whoami();
await pollRigs();
render();
setTimeout(pollLoop, POLL_S * 1000);
