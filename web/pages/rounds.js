import { api, h, problemList } from "../api.js";

export async function roundsPage(session) {
  const canCreate = session.me && session.me.role !== "viewer";
  const [rounds, plans, surveys, rigs] = await Promise.all([api("GET", "/api/rounds"), api("GET", "/api/plans"), api("GET", "/api/surveys"), api("GET", "/api/rigs")]);
  const err = h("div");
  const plan = h("select", { name: "plan_id", required: true }, plans.map((p) => h("option", { value: p.id }, `${p.id}: ${p.name} (${p.n_holes} holes, ${p.frame} frame)`)));
  const survey = h("select", { name: "survey_id" }, h("option", { value: "" }, "none (plan in the rig frame)"), surveys.map((s) => h("option", { value: s.id }, `${s.id}: ${s.name} (RMS ${(s.registration.rms_m * 1000).toFixed(1)} mm)`)));
  if (surveys.length) survey.value = String(surveys[0].id);
  const rig = h("select", { name: "rig_id" }, rigs.map((r) => h("option", { value: r.rig_id }, `${r.rig_id}${r.online ? "" : " (offline)"}`)));
  const form = h("form", {
    onsubmit: async (e) => {
      e.preventDefault();
      err.replaceChildren();
      try {
        const r = await api("POST", "/api/rounds", { plan_id: Number(plan.value), survey_id: survey.value ? Number(survey.value) : null, rig_id: rig.value });
        location.hash = `#/rounds/${r.id}`;
      } catch (x) { err.replaceChildren(problemList(x)); }
    },
  }, h("label", {}, "Plan", plan), h("label", {}, "Survey", survey), h("label", {}, "Rig", rig), err,
  h("button", { class: "primary", type: "submit", disabled: !plans.length }, "Create round"));
  const rows = rounds.map((r) => h("tr", {}, h("td", {}, h("a", { href: `#/rounds/${r.id}` }, `Round ${r.id}`)),
    h("td", {}, h("span", { class: `badge ${r.status}` }, r.status)), h("td", {}, `plan ${r.plan_id}`), h("td", {}, r.survey_id ? `survey ${r.survey_id}` : ""),
    h("td", {}, r.rig_id), h("td", {}, r.approved_by ? `approved by ${r.approved_by}` : ""), h("td", {}, new Date(r.created_at).toLocaleString())));
  return h("div", {}, h("h1", {}, "Rounds"),
    canCreate ? h("section", { class: "card" }, h("h2", {}, "New round"), plans.length ? form : h("p", {}, "Upload a plan first: ", h("a", { href: "#/plans" }, "Plans"))) : null,
    h("section", { class: "card" }, h("h2", {}, "Rounds"), rounds.length ? h("table", {}, h("tbody", {}, rows)) : h("p", { class: "muted" }, "No round yet.")));
}
