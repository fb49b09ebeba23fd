// A face view: the holes' collars as seen from behind the rig, looking at the face (rig frame:
// x forward, y left, z up; so the drawing's right is -y and its up is +z).
import { h } from "./api.js";

export const TYPE_COLOURS = { cut: "#cf222e", stoping: "#0969da", contour: "#8250df", lifter: "#9a6700", relief: "#57606a", undefined: "#57606a" };
export const STATUS_COLOURS = { planned: "#8c959f", excluded: "#d0d7de", unreachable: "#cf222e", drilling: "#0969da", drilled: "#1a7f37", skipped: "#bf8700" };

const SVGNS = "http://www.w3.org/2000/svg";
function s(tag, attrs, text) {
  const el = document.createElementNS(SVGNS, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
  if (text !== undefined) el.textContent = text;
  return el;
}

// holes: [{id, x, y, colour, label, title, current}] with x to the right and y up, metres.
export function faceSvg(holes, { width = 640, height = 420 } = {}) {
  const svg = s("svg", { viewBox: `0 0 ${width} ${height}`, role: "img", "aria-label": "face view of the holes" });
  if (!holes.length) return svg;
  const xs = holes.map((p) => p.x), ys = holes.map((p) => p.y);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const pad = 40;
  const k = Math.min((width - 2 * pad) / Math.max(x1 - x0, 0.5), (height - 2 * pad) / Math.max(y1 - y0, 0.5));
  const cx = (width - (x1 - x0) * k) / 2, cy = (height - (y1 - y0) * k) / 2;
  const X = (x) => cx + (x - x0) * k, Y = (y) => height - (cy + (y - y0) * k);
  svg.append(s("text", { x: 8, y: height - 8, "font-size": 11, fill: "#5f6b76" }, `1 m = ${k.toFixed(0)} px · seen from the rig`));
  for (const p of holes) {
    const g = s("g", { "data-hole": p.id, class: "hole" });
    g.append(s("circle", { cx: X(p.x), cy: Y(p.y), r: p.current ? 9 : 6, fill: p.colour, stroke: p.current ? "#000" : "#fff", "stroke-width": p.current ? 2.5 : 1 }));
    g.append(s("text", { x: X(p.x) + 8, y: Y(p.y) - 6, "font-size": 10, fill: "#24292f" }, p.label));
    g.append(s("title", {}, p.title || p.label));
    svg.append(g);
  }
  return svg;
}

export function legend(colours) {
  return h("div", { class: "legend" }, Object.entries(colours).map(([k, c]) => h("span", {}, h("i", { style: `background:${c}` }), k)));
}
