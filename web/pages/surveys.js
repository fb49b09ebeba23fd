import { api, flash, h, problemList } from "../api.js";

const TEMPLATE = {
  version: 1,
  name: "set-up of today",
  sigma_m: 0.003,
  rig_targets: [
    { name: "R1", scan: [0, 0, 0] },
    { name: "R2", scan: [0, 0, 0] },
    { name: "R3", scan: [0, 0, 0] },
  ],
  face_targets: [],
};

function registrationView(s) {
  const r = s.registration;
  return h("div", {},
    h("p", {}, "RMS ", h("strong", { class: r.rms_m <= r.rms_tolerance_m ? "ok" : "bad" }, `${(r.rms_m * 1000).toFixed(1)} mm`),
      ` (tolerance ${(r.rms_tolerance_m * 1000).toFixed(0)} mm)`),
    r.warnings.length ? h("ul", { class: "warn" }, r.warnings.map((w) => h("li", {}, w))) : null,
    h("table", {}, h("thead", {}, h("tr", {}, ["target", "set", "residual x, y, z (mm)", "|residual| (mm)"].map((t) => h("th", {}, t)))),
      h("tbody", {}, r.targets.map((t) => h("tr", {}, h("td", {}, t.name), h("td", {}, t.stage),
        h("td", {}, t.residual_m.map((v) => (v * 1000).toFixed(1)).join(", ")), h("td", { class: "num" }, (t.error_m * 1000).toFixed(1)))))),
    h("details", {}, h("summary", {}, "T_rig_plan (maps plan points into the rig frame)"),
      h("pre", {}, r.T_rig_plan.map((row) => row.map((v) => v.toFixed(4).padStart(11)).join(" ")).join("\n"))));
}

async function uncertaintyView(survey, plans) {
  const site = plans.filter((p) => p.frame === "plan");
  const out = h("div");
  if (!site.length) return h("p", { class: "muted" }, "Upload a site-frame plan to see what this registration means for each hole.");
  const sel = h("select", { name: "plan" }, site.map((p) => h("option", { value: p.id }, `${p.id}: ${p.name}`)));
  const show = async () => {
    const rows = await api("GET", `/api/surveys/${survey.id}/uncertainty?plan_id=${sel.value}`);
    const max = Math.max(...rows.map((r) => r.sigma_m));
    out.replaceChildren(h("p", {}, `largest 1σ collar error from registration alone: ${(max * 1000).toFixed(1)} mm`),
      h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "hole"), h("th", { class: "num" }, "1σ (mm)"))),
        h("tbody", {}, rows.map((r) => h("tr", {}, h("td", {}, r.id), h("td", { class: "num" }, (r.sigma_m * 1000).toFixed(1)))))));
  };
  sel.addEventListener("change", show);
  await show();
  return h("div", {}, h("label", {}, "Per-hole registration uncertainty for plan ", sel), out);
}

export async function surveysPage(session) {
  const canEnter = session.me && session.me.role !== "viewer";
  const [surveys, plans] = await Promise.all([api("GET", "/api/surveys"), api("GET", "/api/plans")]);
  const err = h("div", { id: "survey-errors" });
  const text = h("textarea", { name: "survey", rows: 16 }, JSON.stringify(TEMPLATE, null, 2));
  const file = h("input", { type: "file", accept: ".json", onchange: async (e) => { text.value = await e.target.files[0].text(); } });
  const form = h("form", {
    onsubmit: async (e) => {
      e.preventDefault();
      err.replaceChildren();
      try {
        const s = await api("POST", "/api/surveys", text.value);
        flash(`Survey ${s.id} registered: RMS ${(s.registration.rms_m * 1000).toFixed(1)} mm`);
        window.dispatchEvent(new HashChangeEvent("hashchange"));
      } catch (x) { err.replaceChildren(problemList(x)); }
    },
  }, h("p", { class: "muted" }, "The scanner's measurements of the rig's targets (R1, R2, R3 on the chassis) and, when the scanner's frame is not the plan's, of face targets with known plan coordinates. Enter them here or load a survey file."),
  h("label", {}, "Survey file ", file), text, err, h("button", { class: "primary", type: "submit" }, "Register"));
  const list = [];
  for (const s of surveys) {
    list.push(h("section", { class: "card" }, h("h2", {}, `Survey ${s.id}: ${s.name}`),
      h("p", { class: "muted" }, `by ${s.created_by}, ${new Date(s.created_at).toLocaleString()}`),
      h("div", { class: "row" }, registrationView(s), await uncertaintyView(s, plans))));
  }
  return h("div", {}, h("h1", {}, "Surveys and registration"),
    canEnter ? h("section", { class: "card" }, h("h2", {}, "Enter a survey"), form) : null,
    ...(list.length ? list : [h("p", { class: "muted" }, "No survey yet.")]));
}
