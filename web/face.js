// A face view engineers read: the holes' collars as seen from behind the rig, looking at the
// face (rig frame: x forward, y left, z up; so the drawing's right is -y and its up is +z).
//
// - the outline: the convex hull of the contour and lifter collars (the profile they follow);
// - each hole's type by its symbol and outline colour, its state by its fill;
// - a drilled hole's deviation as an arrow from the planned to the drilled collar, ARROW_SCALE×;
// - ids as labels placed where they collide with no other label or symbol (a hole whose label
//   finds no room keeps its id on hover and in the table);
// - the current hole drawn large and outlined black, the next ones of the sequence numbered and
//   joined to it by a dotted line.
import { h } from "./api.js";
import { HOLE_FILLS } from "./wire.js";

export const TYPE_COLOURS = { cut: "#cf222e", relief: "#57606a", stoping: "#0969da", contour: "#8250df", lifter: "#9a6700", undefined: "#57606a" };
export const TYPE_SYMBOLS = { cut: "diamond", relief: "ring", stoping: "circle", contour: "square", lifter: "triangle", undefined: "circle" };
export const FILLS = HOLE_FILLS;  // one palette with the 3D view (server/colours.py)
export const ARROW_SCALE = 10;
const CURRENT_R = 9;

const SVGNS = "http://www.w3.org/2000/svg";
function s(tag, attrs, text) {
  const el = document.createElementNS(SVGNS, tag);
  for (const [k, v] of Object.entries(attrs)) if (v !== null && v !== undefined) el.setAttribute(k, v);
  if (text !== undefined) el.textContent = text;
  return el;
}

// The hole's state as one fill: the server's (HoleOut.shown: its e against its type's tolerance
// once it has one, else its status), the 3D view's too.
export function fillOf(hole) {
  return FILLS[hole.shown] ? hole.shown : "planned";
}

function symbol(kind, x, y, r, attrs) {
  if (kind === "diamond") return s("polygon", { points: `${x},${y - r * 1.3} ${x + r * 1.3},${y} ${x},${y + r * 1.3} ${x - r * 1.3},${y}`, ...attrs });
  if (kind === "square") return s("rect", { x: x - r, y: y - r, width: 2 * r, height: 2 * r, ...attrs });
  if (kind === "triangle") return s("polygon", { points: `${x},${y - r * 1.2} ${x + r * 1.15},${y + r * 0.8} ${x - r * 1.15},${y + r * 0.8}`, ...attrs });
  if (kind === "ring") return s("circle", { cx: x, cy: y, r, ...attrs, "stroke-width": 2.5, "fill-opacity": 0.35 });
  return s("circle", { cx: x, cy: y, r, ...attrs });
}

// Andrew's monotone chain: the convex hull of [x, y] points, counter-clockwise.
export function convexHull(points) {
  const p = [...points].sort((a, b) => a[0] - b[0] || a[1] - b[1]);
  if (p.length < 3) return p;
  const cross = (o, a, b) => (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
  const lower = [], upper = [];
  for (const q of p) { while (lower.length >= 2 && cross(lower.at(-2), lower.at(-1), q) <= 0) lower.pop(); lower.push(q); }
  for (const q of p.reverse()) { while (upper.length >= 2 && cross(upper.at(-2), upper.at(-1), q) <= 0) upper.pop(); upper.push(q); }
  return lower.slice(0, -1).concat(upper.slice(0, -1));
}

// The face as seen looking along the holes: right = d̂ × ẑ, up = ẑ, with d̂ the holes' mean
// direction (collar → toe). In the rig frame (d̂ ≈ x̂) that is right = −y; in a site frame it is
// the drift's own face, whatever its heading.
export function faceCoords(holes) {
  const d = [0, 0, 0];
  for (const x of holes) for (let i = 0; i < 3; i++) d[i] += x.toe[i] - x.collar[i];
  let right = [d[1], -d[0], 0];  // d × ẑ
  const n = Math.hypot(right[0], right[1]);
  right = n > 1e-9 ? [right[0] / n, right[1] / n, 0] : [0, -1, 0];
  return holes.map((x) => ({ x: x.collar[0] * right[0] + x.collar[1] * right[1], y: x.collar[2] }));
}

const overlaps = (a, b) => a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1;

// holes: [{id, x, y, type, fill, drilled: {x, y} | null, current, next (1, 2, …) | null, title}]
// with x to the right and y up, metres.
export function faceSvg(holes, { width = 640, height = 420 } = {}) {
  const svg = s("svg", { class: "face-view", viewBox: `0 0 ${width} ${height}`, role: "img", "aria-label": "face view of the holes" });
  if (!holes.length) return svg;
  const xs = holes.map((p) => p.x), ys = holes.map((p) => p.y);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const pad = 34, foot = 18;
  const k = Math.min((width - 2 * pad) / Math.max(x1 - x0, 0.5), (height - 2 * pad - foot) / Math.max(y1 - y0, 0.5));
  const cx = (width - (x1 - x0) * k) / 2, cy = (height - foot - (y1 - y0) * k) / 2;
  const X = (x) => cx + (x - x0) * k, Y = (y) => height - foot - (cy + (y - y0) * k);
  const r = Math.max(3.5, Math.min(7, k * 0.09));

  svg.append(s("defs", {}), s("text", { x: 8, y: height - 5, "font-size": 11, fill: "#5f6b76", class: "scale-note" },
    `1 m = ${k.toFixed(0)} px · seen from the rig · deviation arrows ×${ARROW_SCALE}`));
  svg.querySelector("defs").append(s("marker", { id: "arrowhead", viewBox: "0 0 10 10", refX: 9, refY: 5, markerWidth: 6, markerHeight: 6, orient: "auto-start-reverse" }));
  svg.querySelector("marker").append(s("path", { d: "M0,0 L10,5 L0,10 z", fill: "#24292f" }));

  const rim = holes.filter((p) => p.type === "contour" || p.type === "lifter");
  const hull = convexHull((rim.length >= 3 ? rim : holes).map((p) => [X(p.x), Y(p.y)]));
  if (hull.length >= 3) {
    const outline = s("polygon", { class: "outline", points: hull.map((q) => q.join(",")).join(" "), fill: "none", stroke: "#8c959f", "stroke-width": 1.5, "stroke-dasharray": "6 4" });
    outline.append(s("title", {}, rim.length >= 3 ? "outline: through the contour and lifter collars" : "outline: around the holes (the plan has no contour)"));
    svg.append(outline);
  }

  // the sequence: the current hole, then the next ones, joined
  const seq = holes.filter((p) => p.current || p.next).sort((a, b) => (a.current ? 0 : a.next) - (b.current ? 0 : b.next));
  if (seq.length >= 2) svg.append(s("polyline", { class: "sequence", points: seq.map((p) => `${X(p.x)},${Y(p.y)}`).join(" "), fill: "none", stroke: "#24292f", "stroke-width": 1.2, "stroke-dasharray": "2 3" }));

  const rOf = (p) => (p.current ? CURRENT_R : r) * 1.3;  // a diamond's reach
  const taken = holes.map((p) => ({ x0: X(p.x) - rOf(p) - 1, x1: X(p.x) + rOf(p) + 1, y0: Y(p.y) - rOf(p) - 1, y1: Y(p.y) + rOf(p) + 1 }));
  for (const p of holes) {
    const px = X(p.x), py = Y(p.y);
    const g = s("g", { "data-hole": p.id, "data-type": p.type || "undefined", "data-fill": p.fill, class: `hole${p.current ? " current" : ""}${p.next ? " next" : ""}` });
    if (p.drilled) {
      const ax = px + (X(p.drilled.x) - px) * ARROW_SCALE, ay = py + (Y(p.drilled.y) - py) * ARROW_SCALE;
      if (Math.hypot(ax - px, ay - py) > 1.5) g.append(s("line", { class: "deviation", x1: px, y1: py, x2: ax, y2: ay, stroke: "#24292f", "stroke-width": 1.3, "marker-end": "url(#arrowhead)" }));
      const dx = X(p.drilled.x), dy = Y(p.drilled.y);  // the drilled collar, true to scale: a cross
      g.append(s("path", { class: "drilled", d: `M${dx - 2},${dy} L${dx + 2},${dy} M${dx},${dy - 2} L${dx},${dy + 2}`, stroke: "#24292f", "stroke-width": 1.2 }));
    }
    const kind = TYPE_SYMBOLS[p.type] || "circle";
    // the current hole: its symbol large, outlined black (one shape per hole: what tools read)
    g.append(symbol(kind, px, py, p.current ? CURRENT_R : r, {
      class: "symbol", fill: FILLS[p.fill] || p.fill || FILLS.planned,
      stroke: p.current ? "#000" : TYPE_COLOURS[p.type] || TYPE_COLOURS.undefined, "stroke-width": p.current ? 2.5 : 1.8,
    }));
    if (p.fill === "unreachable") g.append(s("path", { d: `M${px - r},${py - r} L${px + r},${py + r} M${px + r},${py - r} L${px - r},${py + r}`, stroke: "#fff", "stroke-width": 1.5 }));
    if (p.next) g.append(s("text", { class: "next-mark", x: px, y: py + 3, "font-size": 8, "text-anchor": "middle", fill: "#fff", "font-weight": "bold" }, String(p.next)));
    g.append(s("title", {}, p.title || p.id));
    svg.append(g);
  }

  // labels last, each where it collides with nothing drawn so far (symbols and labels)
  const W = (t) => 6.2 * String(t).length + 2, H = 11;
  const spots = [[1, -1], [1, 1], [-1, -1], [-1, 1], [1, 0], [-1, 0], [0, -1], [0, 1]];
  for (const p of holes) {
    const px = X(p.x), py = Y(p.y), w = W(p.id), rr = rOf(p);
    for (const [sx, sy] of spots) {
      const gap = rr + 1.5;  // clear of its own symbol's box (rr + 1)
      const lx = sx > 0 ? px + gap : sx < 0 ? px - gap - w : px - w / 2;
      const ly = sy < 0 ? py - gap - H : sy > 0 ? py + gap : py - H / 2;
      const box = { x0: lx, x1: lx + w, y0: ly, y1: ly + H };
      if (box.x0 < 1 || box.x1 > width - 1 || box.y0 < 1 || box.y1 > height - foot) continue;
      if (taken.some((b) => overlaps(b, box))) continue;
      taken.push(box);
      svg.querySelector(`g[data-hole="${CSS.escape(p.id)}"]`).append(
        s("text", { class: "label", x: lx + 1, y: ly + H - 2, "font-size": 10, fill: "#24292f" }, p.id));
      break;
    }
  }
  return svg;
}

export function legend(entries) {
  return h("div", { class: "legend" }, entries.map(([name, swatch]) => h("span", {}, swatch, name)));
}

export function typeLegend() {
  return legend(Object.keys(TYPE_SYMBOLS).filter((t) => t !== "undefined").map((t) => {
    const icon = s("svg", { viewBox: "0 0 20 20", width: 14, height: 14, class: "sym" });
    icon.append(symbol(TYPE_SYMBOLS[t], 10, 10, 6, { fill: "#ffffff", stroke: TYPE_COLOURS[t], "stroke-width": 2.5 }));
    return [t, icon];
  }));
}

export function fillLegend(names = Object.keys(FILLS)) {
  return legend(names.map((n) => [n, h("i", { style: `background:${FILLS[n]}` })]));
}
