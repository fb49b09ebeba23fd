// One round: checklist and approval, start and control, live progress, face view, 3D view, report.
import { api, cm, flash, h, problemList } from "../api.js";
import { faceSvg, fillLegend, fillOf, typeLegend } from "../face.js";
import { resetRigs } from "../reset.js";
import { EVENT_KIND as EV, LATCHED_PHASES, PHASE, ROUND_STATUS as S, STARTED, STOPPED, TERMINAL } from "../wire.js";

export async function roundPage(id, session) {
  let rnd = await api("GET", `/api/rounds/${id}`);
  let state = rnd.state;
  const events = [];
  const el = h("div", { id: "round" });
  const canAct = session.me && session.me.role !== "viewer";

  // A GET that was under way while this page wrote must not draw the state from before the write
  // (the operator's click would seem to bounce back): every write bumps `writes`, before and after.
  let writes = 0;
  async function fetchRound() {  // rejects when the GET fails; draws nothing once closed
    const w = writes;
    const r = await api("GET", `/api/rounds/${id}`);
    if (w === writes && !closed) { rnd = r; draw(); }
  }
  async function refresh() {
    try { await fetchRound(); } catch { /* the next event refreshes */ }
  }
  async function write(method, path, body) {
    writes++;
    try { return await api(method, path, body); } finally { writes++; }
  }

  const act = (verb, opts = {}) => async () => {
    try {
      rnd = await write("POST", `/api/rounds/${id}/${verb}`, opts.body);
      flash(opts.done || `${verb}: done`);
    } catch (x) { flash(x.message, true); }
    draw();
  };

  // Exclusions show at once and go to the server one PUT at a time, each with the latest set.
  let excluding = Promise.resolve(), queued = 0;
  function setExcluded(holeId, on) {
    const now = new Set(rnd.excluded);
    if (on) now.add(holeId); else now.delete(holeId);
    excludeSet(now);
  }
  function excludeSet(now) {
    const holes = [...now];
    rnd = { ...rnd, excluded: holes, holes: rnd.holes.map((x) => ({ ...x, excluded: now.has(x.id) })) };
    draw();
    queued++;
    excluding = excluding.then(async () => {
      try {
        const r = await write("PUT", `/api/rounds/${id}/excluded`, { holes });
        if (--queued === 0) { rnd = r; draw(); }
      } catch (x) { queued--; flash(x.message, true); await refresh(); }
    });
  }

  function header() {
    const drilled = rnd.holes.filter((x) => x.status === "drilled").length;
    const planned = rnd.holes.filter((x) => !x.excluded).length;
    const pct = planned ? Math.round((100 * drilled) / planned) : 0;
    return h("section", { class: "card" },
      h("div", { class: "actions" },
        h("h1", { style: "margin:0" }, `Round ${rnd.id}`),
        h("span", { class: `badge ${rnd.status}`, id: "round-status" }, rnd.status),
        h("span", { class: "muted" }, `plan ${rnd.plan_id} · ${rnd.survey_id ? `survey ${rnd.survey_id} · ` : ""}rig ${rnd.rig_id} ${rnd.rig_online ? "online" : "OFFLINE"}`),
        canAct ? h("button", { class: "estop big", id: "estop", style: "margin-left:auto", onclick: act("estop", { done: "E-stop confirmed by the rig" }) }, "E-STOP") : null),
      h("p", { id: "progress-text" }, `${drilled} of ${planned} holes drilled`,
        state ? ` · phase ${state.phase}${state.hole ? ` · hole ${state.hole}` : ""}${depthText()} · t ${state.t_s.toFixed(1)} s` : "",
        state && state.faults && state.faults.length ? h("strong", { class: "bad" }, ` · ${state.faults.join("; ")}`) : ""),
      h("p", { id: "time-left", class: "muted" }, timeLeft()),
      cutWarning(),
      h("div", { class: "progress" }, h("div", { style: `width:${pct}%` })));
  }

  // The cut's holes the rig skipped (each with the rig's reason), and once the round ended
  // those it never drilled (the server's list, RoundDetail.cut_not_drilled).
  function cutWarning() {
    const ids = rnd.cut_not_drilled || [];
    if (!ids.length) return null;
    const why = (hid) => { const e = events.filter((x) => x.kind === EV.HOLE_SKIPPED && x.data.hole === hid).pop(); return e ? `hole ${hid} skipped (${e.data.reason})` : `hole ${hid} not drilled`; };
    const them = ids.length === 1 ? "it" : "them";
    return h("p", { class: "bad", id: "cut-warning" }, h("strong", {}, `The cut is not whole: ${ids.map(why).join("; ")}. Fired so, the round may not break out: drill ${them} before the round is charged.`));
  }

  // The current hole's depth: the rock drill's travel since collaring began (the controller's own
  // measure, controller/sequencer/phases.py: rock_drill_m − its value at the start of COLLAR),
  // from the first COLLAR state this page saw for the hole (within a state period, 50 ms).
  let drillFrom = null;
  function noteDrill() {
    if (state && state.phase === PHASE.COLLAR && (!drillFrom || drillFrom.hole !== state.hole)) drillFrom = { hole: state.hole, r0: state.rock_drill_m };
  }
  function depthText() {
    if (!state || ![PHASE.COLLAR, PHASE.DRILL].includes(state.phase) || !drillFrom || drillFrom.hole !== state.hole) return "";
    const x = rnd.holes.find((y) => y.id === state.hole);
    const length = x ? Math.hypot(...x.toe_rig_m.map((v, i) => v - x.collar_rig_m[i])) : null;
    const depth = Math.max(0, state.rock_drill_m - drillFrom.r0);
    return ` · drilled ${depth.toFixed(2)}${length ? ` of ${length.toFixed(2)}` : ""} m`;
  }

  // The controller's prediction (controller/predict.py): the round's time at its start, and at
  // each hole's start the time of the holes left (the rock's penetration as drilled so far).
  // Before the start, the approval's: the same prediction, made by the server.
  function timeLeft() {
    const started = events.filter((e) => e.kind === EV.ROUND_STARTED && e.data.predicted_s != null).pop();
    const hole = events.filter((e) => e.kind === EV.HOLE_STARTED && e.data.remaining_s != null).pop();
    const parts = [];
    if (started) parts.push(`predicted round time ${minutes(started.data.predicted_s)}`);
    else if (rnd.drill_order && rnd.drill_order.predicted_s != null) {
      parts.push(`predicted round time ${minutes(rnd.drill_order.predicted_s)} (at the approval, by the server with ${rnd.drill_order.model || "the console's model"}; the rig predicts it again at the start)`);
    }
    if (hole && STARTED.includes(rnd.status) && !TERMINAL.includes(rnd.status)) {
      const now = state && typeof state.t_s === "number" ? state.t_s : hole.t_s;
      const stop = stopped(hole.t_s, now);
      const left = Math.max(0, hole.data.remaining_s - Math.max(0, now - hole.t_s - stop.s));
      const finish = new Date(Date.now() + left * 1000);
      const at = finish.toLocaleTimeString([], { hour: "2-digit", minute: "2-digit" });
      parts.push(stop.now
        ? `time remaining ${minutes(left)}, held while the rig is stopped · finish about ${at} if resumed now`
        : `time remaining ${minutes(left)} · finish about ${at}`);
    }
    return parts.join(" · ");
  }

  // The order the check found (the approval fixes it): said to be stale once the holes left
  // out differ from those it ordered, as the approval then orders them again.
  function checkOrder() {
    const ordered = [...rnd.check_order.ids].sort().join(" ");
    const kept = rnd.holes.filter((x) => !x.excluded && x.reachable).map((x) => x.id).sort().join(" ");
    return ordered === kept
      ? `at the check: ${rnd.check_order.text}; the approval fixes this order (unless the rig's model or the order settings change first)`
      : `at the check, before holes were left out or taken back: ${rnd.check_order.text}; the approval orders the holes it approves again`;
  }

  // The rig's time stopped (paused, e-stop, fault, until resumed) since rig time t0, and whether
  // it is stopped now: the holes left do not count down while nothing drills.
  function stopped(t0, now) {
    let s = 0, from = null;
    for (const e of events) {
      if (e.t_s < t0) continue;
      if ([EV.PAUSED, EV.ESTOP, EV.FAULT].includes(e.kind)) { if (from === null) from = e.t_s; }
      else if (e.kind === EV.RESUMED && from !== null) { s += e.t_s - from; from = null; }
    }
    if (from !== null) s += Math.max(0, now - from);
    return { s, now: from !== null };
  }

  function minutes(s) {
    const m = Math.floor(s / 60);
    return m ? `${m} min ${Math.round(s - 60 * m)} s` : `${Math.round(s)} s`;
  }

  // Checklist items the operator may accept, each by ticking it: holes the registration cannot
  // hold within tolerance, holes of the cut left out (the server refuses the approval otherwise).
  const ACCEPTABLE = {
    holdable: { id: "accept-unheld", field: "accept_unheld", text: " I accept the holes that cannot be held within their tolerance: they are drilled as planned and may lie out of it" },
    cut: { id: "accept-cut", field: "accept_cut_left_out", text: " I accept that holes of the cut are left out: the round may not break out without them" },
  };
  // A tick accepts the holes the item named when ticked, and the approval names them: once
  // it names other holes (more left out, say) the box is clear again, and the server refuses
  // an approval naming others than it does now (another operator's change meanwhile).
  const accepted = {};
  const ticked = (i) => Array.isArray(i.holes) && accepted[i.key] === JSON.stringify(i.holes);
  function acceptance(open, pre) {
    if (!pre || !canAct) return [];
    return open.map((i) => h("label", { class: "accept" },
      h("input", { type: "checkbox", id: ACCEPTABLE[i.key].id, checked: ticked(i), onchange: (e) => { accepted[i.key] = e.target.checked ? JSON.stringify(i.holes) : null; draw(); } }),
      ACCEPTABLE[i.key].text));
  }

  function controls() {
    const s = rnd.status;
    const pre = !STARTED.includes(s);
    const open = rnd.checklist.filter((i) => !i.ok && i.key in ACCEPTABLE);
    const approvable = rnd.checklist.every((i) => i.ok || open.includes(i)) && open.every(ticked);
    const body = open.length ? Object.fromEntries(open.filter(ticked).map((i) => [ACCEPTABLE[i.key].field, i.holes])) : undefined;
    return h("section", { class: "card" }, h("h2", {}, "Approval"),
      h("ul", { class: "checklist", id: "checklist" }, rnd.checklist.map((i) => h("li", { class: i.ok ? "ok" : "bad", "data-key": i.key }, i.text))),
      rnd.approved_by ? h("p", {}, `approved by ${rnd.approved_by} at ${new Date(rnd.approved_at).toLocaleString()}`) : null,
      rnd.drill_order ? h("p", { id: "drill-order" }, `${rnd.drill_order.text}; the start sends this order`) : null,
      !rnd.drill_order && rnd.check_order ? h("p", { id: "check-order" }, checkOrder()) : null,
      rnd.move_total_s ? h("p", { class: "muted", id: "check-travel" }, `at the check, by the rig: boom moves ${rnd.move_total_s.toFixed(0)} s in the plan's order from the parked boom (moves only; the holes table's move column), not the drilling order's`) : null,
      ...acceptance(open, pre),
      canAct ? h("div", { class: "actions" },
        h("button", { id: "btn-check", disabled: !pre, onclick: act("check", { done: "checked" }) }, "Check reachability"),
        h("button", { id: "btn-approve", disabled: !pre || !approvable || s === S.APPROVED, onclick: act("approve", { done: "approved", body }) }, "Approve"),
        h("button", { id: "btn-start", class: "primary", disabled: s !== S.APPROVED, onclick: act("start", { done: "round started" }) }, "Start"),
        h("button", { id: "btn-pause", disabled: s !== S.RUNNING, onclick: act("pause") }, "Pause"),
        h("button", { id: "btn-reset", disabled: !STOPPED.includes(s) && !(state && LATCHED_PHASES.includes(state.phase)), onclick: async () => { if (await resetRigs([rnd.rig_id])) await refresh(); } }, "Reset e-stop"),
        h("button", { id: "btn-resume", disabled: ![S.PAUSED, S.FAULT].includes(s), onclick: () => confirm(`Resume round ${rnd.id}? The boom moves again at once.`) && act("resume")() }, "Resume"),
        h("button", { id: "btn-abort", disabled: ![S.RUNNING, S.PAUSED, S.FAULT, S.ESTOP].includes(s), onclick: () => confirm("Abort the round? Drilled holes stay drilled.") && act("abort")() }, "Abort")) : null,
      faceScan(pre));
  }

  // The survey scanner's scan of the face (PLY), before the start: where the rock is on each
  // hole's axis, so the feed runs fast to just before it. A new scan voids the approval.
  const scanInputs = { file: h("input", { type: "file", accept: ".ply", id: "face-scan-file" }), frame: null, survey: undefined, err: h("div") };
  function faceScan(pre) {
    const fs = rnd.face_scan;
    const info = fs
      ? h("p", { id: "face-scan-info" }, `face scan ${fs.filename} (${fs.frame} frame): ${fs.n_points} points, ${fs.holes_on_scan} of ${rnd.holes.length} holes on it · by ${fs.created_by}`)
      : h("p", { id: "face-scan-info", class: "muted" }, "no face scan uploaded: the feed creeps the last 15 cm before each planned collar (a simulated rig's own scan is used if it has one)");
    if (!canAct || !pre) return h("div", {}, info);
    // The same inputs through every redraw (a live update redraws this box): a file chosen, or
    // a frame picked, stays chosen until the operator attaches it.
    const f = scanInputs.file;
    if (scanInputs.survey !== rnd.survey_id) {
      scanInputs.survey = rnd.survey_id;
      scanInputs.frame = h("select", { id: "face-scan-frame" },
        h("option", { value: rnd.survey_id ? "scanner" : "rig" }, rnd.survey_id ? "the scanner's frame (placed by the round's survey)" : "the rig frame"),
        h("option", { value: rnd.survey_id ? "rig" : "scanner" }, rnd.survey_id ? "the rig frame" : "the scanner's frame (needs a survey)"));
    }
    const frame = scanInputs.frame;
    const err = scanInputs.err;
    return h("form", { id: "face-scan", onsubmit: async (e) => {
      e.preventDefault(); err.replaceChildren();
      if (!f.files[0]) { err.replaceChildren(h("p", { class: "bad" }, "choose the scan's PLY file first")); return; }
      const fd = new FormData(); fd.append("file", f.files[0]);
      try { rnd = await write("POST", `/api/rounds/${id}/face-scan?frame=${frame.value}`, fd); f.value = ""; flash("face scan attached"); draw(); } catch (x) { err.replaceChildren(problemList(x)); }
    } }, info, h("label", {}, "Face scan (PLY) ", f), h("label", {}, " in ", frame), err, h("button", { type: "submit" }, "Attach scan"));
  }

  // One e per hole, named by its source: the rig's at contact while drilling, the scanner's
  // once an as-drilled survey is attached (the server decides which: HoleOut.e_source).
  const eText = (x) => (x.e_m === null ? "" : `e ${cm(x.e_m)} cm (${x.e_source}), tolerance ${cm(x.tolerance_m)} cm`);

  function face() {
    const current = state && state.round_id === rnd.rig_round ? state.hole : null;
    const order = rnd.drill_order ? rnd.drill_order.ids : [];
    const left = order.filter((i) => { const x = rnd.holes.find((y) => y.id === i); return x && ["planned", "drilling"].includes(x.status) && i !== current; });
    const next = STARTED.includes(rnd.status) || rnd.status === S.APPROVED ? left.slice(0, 3) : [];
    const pts = rnd.holes.map((x) => ({
      id: x.id, type: x.type, x: -x.collar_rig_m[1], y: x.collar_rig_m[2], current: x.id === current,
      next: next.includes(x.id) ? next.indexOf(x.id) + 1 : null, fill: fillOf(x),
      drilled: x.collar_drilled_rig_m ? { x: -x.collar_drilled_rig_m[1], y: x.collar_drilled_rig_m[2] } : null,
      title: `hole ${x.id} (${x.type}): ${x.status}${x.e_m !== null ? `, ${eText(x)}` : ""}${x.verdict ? `, ${x.verdict}` : ""}${x.reason ? ` (${x.reason})` : ""}`,
    }));
    const note = current ? `current hole ${current}${next.length ? `, next ${next.join(", ")}` : ""}` : next.length ? `first holes ${next.join(", ")}` : "";
    return h("section", { class: "card face", id: "face" }, h("h2", {}, "Face (seen from the rig)"),
      typeLegend(), fillLegend(), note ? h("p", { class: "muted", id: "face-sequence" }, note) : null, faceSvg(pts));
  }

  // Before contact: whether the registration alone can hold the hole; after: the rig's verdict.
  function holdCell(x) {
    if (x.verdict) return h("td", { class: x.verdict === "within" ? "" : "bad", "data-verdict": x.verdict }, x.verdict);
    if (x.cannot_hold) return h("td", { class: "bad", title: x.cannot_hold }, `cannot be held: registration 2σ ${cm(2 * x.registration_sigma_m)} cm`);
    return h("td", { class: "muted" }, x.registration_sigma_m === null ? "" : `registration 2σ ${cm(2 * x.registration_sigma_m)} cm`);
  }

  // Touches on which the front slid on the rock, and how many it was collared again after.
  function slidCell(x) {
    if (!x.slides) return h("td", { class: "muted", "data-slides": 0 }, "");
    const again = x.recollars ? `, collared again ${x.recollars}×` : "";
    return h("td", { class: x.status === "skipped" ? "bad" : "", "data-slides": x.slides }, `${x.slides}×${again}`);
  }

  function holes() {
    const pre = !STARTED.includes(rnd.status);
    // the holes the check found unreachable, not yet left out: one click leaves them all out
    const out = rnd.holes.filter((x) => x.reachable === false && !x.excluded).map((x) => x.id);
    const leaveOut = pre && canAct && out.length
      ? h("button", { id: "exclude-unreachable", onclick: () => excludeSet(new Set([...rnd.excluded, ...out])) },
        `Leave out the ${out.length} unreachable`)
      : null;
    return h("section", { class: "card" }, h("h2", {}, "Holes"), leaveOut, h("table", { id: "holes" },
      h("thead", {}, h("tr", {}, ["hole", "type", "reachable", "move (s)", "status", "e (cm)", "e from", "tolerance (cm)", "tolerance check", "slid", "exclude"].map((t) => h("th", {}, t)))),
      h("tbody", {}, rnd.holes.map((x) => h("tr", { "data-hole": x.id },
        h("td", {}, x.id), h("td", {}, x.type),
        h("td", { class: x.reachable === false ? "bad" : "" }, x.reachable === null ? "not checked" : x.reachable ? "yes" : `no: ${x.reason}`),
        h("td", { class: "num" }, x.move_s ? x.move_s.toFixed(1) : ""), h("td", {}, x.status),
        h("td", { class: `num ${x.e_m !== null && x.e_m > x.tolerance_m ? "bad" : ""}` }, cm(x.e_m)), h("td", { class: "muted" }, x.e_source || ""),
        h("td", { class: "num" }, cm(x.tolerance_m)), holdCell(x), slidCell(x),
        h("td", {}, h("input", { type: "checkbox", checked: x.excluded, disabled: !pre || !canAct, onchange: (e) => setExcluded(x.id, e.target.checked) })))))));
  }

  function viewer() {
    return h("section", { class: "card viewer" }, h("h2", {}, "Boom (3D)"),
      h("p", { id: "viewer-round", class: "muted", hidden: true }),
      h("iframe", { id: "viewer3d", src: `/viewer/${encodeURIComponent(rnd.rig_id)}/`, title: "3D view of the boom and the face", loading: "lazy" }));
  }

  function fmt(v) {
    if (typeof v === "number") return v.toFixed(3);
    if (Array.isArray(v)) return v.map(fmt).join(",");
    return String(v);
  }

  function log() {
    const rows = events.slice(-200).reverse().map((e) => h("tr", {},
      h("td", { class: "num" }, e.t_s.toFixed(1)), h("td", {}, e.kind),
      h("td", {}, Object.entries(e.data).filter(([k]) => !["holes", "joints"].includes(k)).map(([k, v]) => `${k}=${fmt(v)}`).join(" "))));
    return h("section", { class: "card" }, h("h2", {}, "Events"),
      h("div", { class: "events", id: "events" }, h("table", {}, h("tbody", {}, rows))));
  }

  // A hole's time in the round, all phases, and each phase on hover (the report's timings).
  function timeCell(t) {
    if (!t) return h("td", { class: "num muted" }, "");
    const total = Object.values(t).reduce((a, b) => a + b, 0);
    return h("td", { class: "num", title: Object.entries(t).map(([k, v]) => `${k} ${v.toFixed(1)} s`).join(" · ") }, total.toFixed(1));
  }

  const reportBox = h("section", { class: "card", id: "report" });
  // The same file input and its error through every redraw of the report (each drilled hole
  // redraws it): a file chosen while the round goes on stays chosen.
  const drilledInputs = { file: h("input", { type: "file", accept: ".json,.csv,.xml", id: "as-drilled-file" }), err: h("div") };
  let reportAsked = 0;
  async function report() {
    const mine = ++reportAsked;  // an older answer arriving last must not win
    const any = rnd.holes.some((x) => x.status === "drilled");
    if (!any) { reportBox.replaceChildren(h("h2", {}, "Report"), h("p", { class: "muted" }, "The accuracy report appears when the first hole is drilled.")); return; }
    try {
      const r = await api("GET", `/api/rounds/${id}/report?format=json`);
      if (mine !== reportAsked) return;
      const s = r.summary;
      const upErr = drilledInputs.err;
      const f = drilledInputs.file;
      // (replaceChildren writes a null as the text "null": a viewer, who has no upload form, saw it)
      reportBox.replaceChildren(...[h("h2", {}, "Hole accuracy report"),
        h("p", {}, `e here, and in the holes table and the face view: ${rnd.as_drilled_source ? `surveyed (${rnd.as_drilled_source})` : "rig-measured (the controller's encoders and model, not a scanner survey)"}`),
        h("p", {}, `mean e ${cm(s.mean_e)} cm (across the planned axis ${cm(s.mean_e_across)} cm: the boom's aim; the rest is where the rock stood) · max ${cm(s.max_e)} cm · ${r.holes.filter((x) => x.e !== null).length} of ${r.holes.length} holes measured`),
        h("div", { class: "actions" },
          h("a", { href: `/api/rounds/${id}/report?format=html`, target: "_blank", id: "report-html" }, "Open the report (plots, printable)"),
          h("a", { href: `/api/rounds/${id}/report?format=csv&download=true`, id: "report-csv", download: `round-${id}-report.csv` }, "CSV"),
          h("a", { href: `/api/rounds/${id}/report?format=json&download=true` }, "JSON"),
          h("a", { href: `/api/rounds/${id}/report?format=iredes&download=true` }, "IREDES")),
        h("table", { id: "report-holes" }, h("thead", {}, h("tr", {}, h("th", {}, "hole"), ["dx (cm)", "dy (cm)", "dz (cm)", "e (cm)", "e across (cm)", "e along (cm)", "time (s)"].map((t) => h("th", { class: "num" }, t)))),
          h("tbody", {}, r.holes.map((x) => (x.e === null
            ? h("tr", {}, h("td", {}, x.id), h("td", { class: "muted", colspan: 7 }, "not drilled"))
            : h("tr", { "data-hole": x.id }, h("td", {}, x.id), h("td", { class: "num" }, cm(x.dx)), h("td", { class: "num" }, cm(x.dy)), h("td", { class: "num" }, cm(x.dz)), h("td", { class: "num" }, cm(x.e)), h("td", { class: "num" }, cm(x.e_across)), h("td", { class: "num" }, cm(x.e_along)), timeCell(r.timings && r.timings[x.id])))))),
        canAct ? h("form", { onsubmit: async (e) => {
          e.preventDefault(); upErr.replaceChildren();
          if (!f.files.length) { upErr.replaceChildren(h("p", { class: "bad" }, "choose the survey's file first")); return; }
          const fd = new FormData(); fd.append("file", f.files[0]);
          try { rnd = await write("POST", `/api/rounds/${id}/as-drilled`, fd); f.value = ""; flash("as-drilled survey attached"); draw(); } catch (x) { upErr.replaceChildren(problemList(x)); }
        } }, h("label", {}, "Scanner's as-drilled survey (JSON, CSV or IREDES DRPQual) ", f), upErr, h("button", { type: "submit" }, "Attach")) : null].filter(Boolean));
    } catch (x) {
      if (mine !== reportAsked) return;
      drawn.report = null;  // fetched again at the next draw
      reportBox.replaceChildren(h("h2", {}, "Report"), h("p", { class: "bad" }, x.message));
    }
  }

  // Fixed boxes: a redraw replaces their contents, never the 3D view's iframe (moving it reloads it).
  // While the round runs the 3D view comes first, under the header (by the style's order: moving
  // the iframe in the page would reload it); before and after, the approval and the face do.
  const boxes = { header: h("div"), controls: h("div"), face: h("div"), holes: h("div"), log: h("div") };
  const view3d = viewer();
  el.append(boxes.header, h("div", { class: "row" }, boxes.controls, boxes.face), view3d, boxes.holes, reportBox, boxes.log);
  [...el.children].forEach((c, i) => { c.style.order = String(2 * i); });
  // A live update redraws only the boxes whose data changed (a click in the holes table keeps
  // its focus, the report is fetched again only when a hole or the survey changed).
  const drawn = {};
  function put(name, key, build) {
    if (drawn[name] === key) return;
    drawn[name] = key;
    if (name === "report") build(); else boxes[name].replaceChildren(build());
  }
  function draw() {
    view3d.style.order = STARTED.includes(rnd.status) && !TERMINAL.includes(rnd.status) ? "1" : "4";
    // the 3D view is of the rig as it is now: say so when its holes are another round's
    const other = rnd.viewer_round !== null && rnd.viewer_round !== undefined && rnd.viewer_round !== rnd.id;
    const note = view3d.querySelector("#viewer-round");
    note.hidden = !other;
    note.textContent = other ? `The 3D view is of rig ${rnd.rig_id} as it is now, with the holes of round ${rnd.viewer_round}; this round's are in the face view.` : "";
    const round = JSON.stringify(rnd);
    const st = state ? JSON.stringify([state.phase, state.hole, state.faults, state.round_id]) : "";
    put("header", `${round}|${st}|${events.length}`, header);
    put("controls", `${round}|${st}|${JSON.stringify(accepted)}`, controls);  // (a box ticked: Approve)
    put("face", `${round}|${st}`, face);
    put("holes", round, holes);
    put("log", String(events.length), log);
    put("report", JSON.stringify([rnd.holes.map((x) => [x.status, x.e_m]), rnd.as_drilled_source]), report);
  }

  // live: snapshot, then state and events; a lost socket is opened again after 1 s, unless the
  // page is gone or the login ended (4401: the console's poll takes the user to the login)
  let ws = null, closed = false, refetch = null, reconnect = null;
  function connect() {
    if (closed) return;
    ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/api/rounds/${id}/live`);
    ws.onmessage = (m) => {
      const msg = JSON.parse(m.data);
      if (msg.type === "snapshot") { rnd = msg.round; events.splice(0, events.length, ...msg.events); draw(); }
      else if (msg.type === "state") {
        state = msg.state;
        noteDrill();
        const p = document.getElementById("progress-text");
        const fresh = header();
        if (p) p.replaceWith(fresh.querySelector("#progress-text"));
        const t = document.getElementById("time-left");
        if (t) t.replaceWith(fresh.querySelector("#time-left"));
        draw();  // the boxes a new phase or hole changes (keyed: the rest stays as it is)
      } else if (msg.type === "event" || msg.type === "status") {
        if (msg.type === "event") events.push(msg);
        clearTimeout(refetch);
        refetch = setTimeout(refresh, 150);
      }
    };
    ws.onclose = (e) => { if (!closed && e.code !== 4401) reconnect = setTimeout(connect, 1000); };
  }

  // The rig's machine state and phase change without an event of this round (an e-stop pressed
  // on the machine, a round not yet started): the checklist is fetched again when they do.
  let rigSeen = null;
  function onRigs(e) {
    const r = e.detail.find((x) => x.rig_id === rnd.rig_id);
    // (and the round the 3D view shows: a newer round of the rig, created elsewhere)
    const now = r ? JSON.stringify([r.online, r.state && r.state.phase, r.state && r.state.machine_ok, r.viewer_round]) : "gone";
    if (rigSeen !== null && now !== rigSeen) { clearTimeout(refetch); refetch = setTimeout(refresh, 150); }
    rigSeen = now;
  }
  window.addEventListener("jumbo-rigs", onRigs);
  draw();
  connect();
  // After a lost connection: the round fetched again in place and the live socket opened anew
  // (a socket the outage left open may have missed states and events: its snapshot and the
  // states after it replace them); the 3D view's iframe stays as it is. A failed fetch
  // rejects, and the console redraws the whole page (its error shown).
  async function reopen() {
    await fetchRound();
    if (closed) return;
    clearTimeout(reconnect);
    if (ws) { ws.onclose = null; ws.close(); }
    connect();
  }
  return { el, refresh: reopen, cleanup: () => {
    closed = true; if (ws) ws.close(); clearTimeout(refetch); clearTimeout(reconnect);
    window.removeEventListener("jumbo-rigs", onRigs);
  } };
}
