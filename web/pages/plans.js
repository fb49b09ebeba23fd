import { api, flash, h, problemList } from "../api.js";
import { faceCoords, faceSvg, typeLegend, TYPE_COLOURS } from "../face.js";

export async function plansPage(session) {
  const canUpload = session.me && session.me.role !== "viewer";  // a viewer sees only what they can use
  const plans = await api("GET", "/api/plans");
  const err = h("div", { id: "upload-errors" });
  const file = h("input", { type: "file", name: "file", accept: ".json,.csv,.txt,.xml", required: true });
  const form = h("form", {
    onsubmit: async (e) => {
      e.preventDefault();
      err.replaceChildren();
      const fd = new FormData();
      fd.append("file", file.files[0]);
      try {
        const p = await api("POST", "/api/plans", fd);
        flash(`Plan ${p.id} "${p.name}" uploaded: ${p.n_holes} holes`);
        location.hash = `#/plans/${p.id}`;
      } catch (x) { err.replaceChildren(problemList(x)); }
    },
  }, h("div", { class: "row" }, h("div", {}, h("label", {}, "Drill plan file (JSON, CSV or IREDES XML)", file),
    h("button", { class: "primary", type: "submit" }, "Upload")), err));
  const rows = plans.map((p) => h("tr", {},
    h("td", {}, h("a", { href: `#/plans/${p.id}` }, `${p.id}`)), h("td", {}, p.name), h("td", {}, p.filename),
    h("td", {}, p.format), h("td", {}, p.frame), h("td", { class: "num" }, p.n_holes), h("td", {}, p.created_by),
    h("td", {}, new Date(p.created_at).toLocaleString())));
  return h("div", {}, h("h1", {}, "Plans"),
    canUpload ? h("section", { class: "card" }, h("h2", {}, "Upload a plan"), form) : null,
    h("section", { class: "card" }, h("h2", {}, "Plans"),
      plans.length ? h("table", {}, h("thead", {}, h("tr", {}, ["#", "name", "file", "format", "frame", "holes", "by", "uploaded"].map((t) => h("th", {}, t)))), h("tbody", {}, rows))
        : h("p", { class: "muted" }, canUpload ? "No plan yet: upload one above (plans/traelen.json is the paper's Trælen round)." : "No plan yet.")));
}

export async function planPage(id) {
  const p = await api("GET", `/api/plans/${id}`);
  const holes = p.plan.holes;
  // a rig-frame plan as the round page draws it (seen from the rig: right = −y); a site plan
  // looking along its holes
  const at = p.frame === "rig" ? holes.map((x) => ({ x: -x.collar[1], y: x.collar[2] })) : faceCoords(holes);
  const pts = holes.map((x, i) => ({ id: x.id, ...at[i], type: x.type || "undefined", fill: TYPE_COLOURS[x.type || "undefined"], title: `hole ${x.id} (${x.type || "undefined"})` }));
  const frameNote = p.frame === "rig" ? "rig frame: seen from the rig" : "site frame: seen along the holes, elevation up";
  return h("div", {}, h("h1", {}, `Plan ${p.id}: ${p.name}`),
    h("p", {}, `${p.n_holes} holes · ${p.format} · ${frameNote} · uploaded by ${p.created_by} · `,
      h("a", { href: `/api/plans/${p.id}/source` }, "download the file as uploaded")),
    h("section", { class: "card face" }, h("h2", {}, "Face view by hole type"), typeLegend(), faceSvg(pts)),
    h("section", { class: "card" }, h("h2", {}, "Holes"), h("table", {},
      h("thead", {}, h("tr", {}, ["id", "type", "collar x, y, z (m)", "toe x, y, z (m)"].map((t) => h("th", {}, t)))),
      h("tbody", {}, holes.map((x) => h("tr", {}, h("td", {}, x.id), h("td", {}, x.type || ""),
        h("td", {}, x.collar.map((v) => v.toFixed(3)).join(", ")), h("td", {}, x.toe.map((v) => v.toFixed(3)).join(", "))))))));
}
