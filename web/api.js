// The server's API: same origin, the session cookie, the CSRF header on every change.
let csrf = null;
export function setCsrf(token) { csrf = token; }

export class ApiError extends Error {
  constructor(status, detail, problems) {
    super(detail);
    this.status = status;
    this.problems = problems || [];
  }
}

export async function api(method, path, body, { raw = false, signal = undefined } = {}) {
  const opts = { method, headers: {}, credentials: "same-origin", signal };
  if (method !== "GET" && csrf) opts.headers["X-CSRF-Token"] = csrf;
  if (body instanceof FormData) opts.body = body;
  else if (typeof body === "string") { opts.body = body; opts.headers["Content-Type"] = "application/json"; }
  else if (body !== undefined) { opts.body = JSON.stringify(body); opts.headers["Content-Type"] = "application/json"; }
  const r = await fetch(path, opts);
  if (raw && r.ok) return r;
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = text; }
  if (!r.ok) {
    let detail = data && data.detail !== undefined ? data.detail : `${r.status} ${r.statusText}`;
    if (Array.isArray(detail)) detail = detail.map((d) => `${(d.loc || []).join(".")}: ${d.msg}`).join("; ");
    throw new ApiError(r.status, String(detail), data && data.problems);
  }
  return data;
}

export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === null || v === undefined || v === false) continue;
    if (k.startsWith("on")) el.addEventListener(k.slice(2), v);
    else if (k === "class") el.className = v;
    else if (v === true) el.setAttribute(k, "");
    else el.setAttribute(k, v);
  }
  for (const c of children.flat()) if (c !== null && c !== undefined && c !== false) el.append(c instanceof Node ? c : String(c));
  return el;
}

export function flash(msg, error = false) {
  const f = document.getElementById("flash");
  f.textContent = msg;
  f.className = error ? "error" : "";
  f.hidden = false;
  clearTimeout(flash.t);
  flash.t = setTimeout(() => { f.hidden = true; }, error ? 9000 : 3500);
}

export function problemList(err) {
  if (!err.problems || !err.problems.length) return h("div", { class: "errors" }, err.message);
  return h("div", { class: "errors" }, h("strong", {}, err.message),
    h("ul", {}, err.problems.map((p) => h("li", {}, (p.hole !== null && p.hole !== undefined ? `hole ${p.hole}: ` : "") + `${p.field}: ${p.message}`))));
}

export const cm = (m) => (m === null || m === undefined ? "" : (m * 100).toFixed(1));
