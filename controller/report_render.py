"""The accuracy report as JSON, CSV, one self-contained printable HTML page, or an IREDES quality log.

The HTML needs nothing outside itself (no scripts, fonts or links): the table, a face view of
planned and drilled collars with magnified deviation arrows and scale bars, and a histogram of e.
"""

from __future__ import annotations

import csv
import html
import io
import json
import math
from typing import Literal

import numpy as np

from controller.plans.asdrilled import quality_log_iredes
from controller.report import HoleDeviation, Report

ReportFormat = Literal["json", "csv", "html", "iredes"]


def _f(v: float | None, digits: int = 3) -> str:
    return "" if v is None else f"{v:.{digits}f}"


def report_json(r: Report) -> str:
    return json.dumps(r.to_json(), indent=2, ensure_ascii=False) + "\n"


CSV_COLUMNS = (
    "id",
    "type",
    "x1",
    "y1",
    "z1",
    "x",
    "y",
    "z",
    "dx",
    "dy",
    "dz",
    "e",
    "e_across",
    "e_along",
    "tolerance_m",
    "within_tolerance",
    "angle_deviation_deg",
    "depth_deviation_m",
    "toe_source",
)


def report_csv(r: Report) -> str:
    out = io.StringIO()
    s = r.summary
    out.write(f"# plan: {r.plan_name}\n# as-drilled: {r.as_drilled_name}\n# frame: {r.frame}\n")
    out.write("# sign: planned minus drilled (paper eq. 19)\n")
    out.write(
        f"# drilled: {s.drilled} of {s.planned}; mean_e: {_f(s.mean_e, 4)}; max_e: {_f(s.max_e, 4)}; std_e: {_f(s.std_e, 4)}; mean_e_across: {_f(s.mean_e_across, 4)}; within tolerance: {s.within_tolerance}"
        f"{'; cut not drilled: ' + json.dumps(list(s.cut_not_drilled)) if s.cut_not_drilled else ''}\n"
    )
    w = csv.writer(out, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for h in r.holes:
        dc = h.drilled_collar or (None, None, None)
        w.writerow(
            [
                h.id,
                h.type.value,
                *(_f(c, 4) for c in h.planned_collar),
                *(_f(c, 4) for c in dc),
                _f(h.dx, 4),
                _f(h.dy, 4),
                _f(h.dz, 4),
                _f(h.e, 4),
                _f(h.e_across, 4),
                _f(h.e_along, 4),
                _f(h.tolerance_m, 3),
                "" if h.within_tolerance is None else ("yes" if h.within_tolerance else "no"),
                _f(h.angle_deviation_deg, 2),
                _f(h.depth_deviation_m, 3),
                h.toe_source or "",
            ]
        )
    return out.getvalue()


def report_iredes(r: Report) -> str:
    """An IREDES ``DRPQual`` of the drilled holes, in the order the round drilled them (their
    ``DrillSeq``), else in the plan's."""
    rank = {hid: i for i, hid in enumerate(r.drilled_order)}
    drilled = [
        (h.id, h.drilled_collar, h.drilled_toe) for h in r.holes if h.drilled_collar is not None
    ]
    drilled.sort(key=lambda d: rank.get(d[0], len(rank)))  # (stable: the rest in plan order)
    return quality_log_iredes((r.plan_name or "plan")[:64], r.plan_name, r.frame, drilled)


def _nice(x: float) -> float:
    """The largest of 1, 2, 5 × 10ⁿ not above ``x``."""
    p = 10 ** math.floor(math.log10(x))
    return max(m * p for m in (1, 2, 5) if m * p <= x + 1e-12)


def face_view_svg(r: Report, width: int = 640, height: int = 480) -> str:
    """Collars seen from behind the rig, looking along the mean planned hole direction.

    Screen right = d × up, screen up = z made orthogonal to d. Deviation arrows run from the
    planned to the drilled collar, magnified (×1, 2, 5, 10, …) so the largest is about a fifth of the face.
    """
    planned = np.array([h.planned_collar for h in r.holes])
    axes = np.array([np.array(h.planned_toe) - np.array(h.planned_collar) for h in r.holes])
    d = axes.sum(axis=0)
    d /= np.linalg.norm(d)
    up = np.array([0.0, 0.0, 1.0]) - d[2] * d
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-9 else np.array([0.0, 1.0, 0.0])
    right = np.cross(d, up)
    c = planned.mean(axis=0)

    def proj(p: np.ndarray) -> np.ndarray:
        q = np.atleast_2d(p) - c
        return np.stack([q @ right, q @ up], axis=1)

    P = proj(planned)
    span = float(max(np.ptp(P[:, 0]), np.ptp(P[:, 1]), 1.0))
    margin = 60
    scale = min(width, height - 40) / (span * 1.25)
    cx, cy = width / 2, (height - 40) / 2
    es = [h.e for h in r.holes if h.e]
    mag = max(1.0, _nice(0.2 * span / max(es))) if es else 1.0

    def sx(v: float) -> float:
        return cx + (v - (P[:, 0].min() + P[:, 0].max()) / 2) * scale

    def sy(v: float) -> float:
        return cy - (v - (P[:, 1].min() + P[:, 1].max()) / 2) * scale

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" width="{width}" height="{height}" role="img" aria-label="Face view of planned and drilled collars">',
        '<defs><marker id="arrow" viewBox="0 0 10 10" refX="9" refY="5" markerWidth="5" markerHeight="5" orient="auto-start-reverse"><path d="M0,0 L10,5 L0,10 z" fill="#333"/></marker></defs>',
        f'<rect x="0" y="0" width="{width}" height="{height}" fill="white" stroke="#ccc"/>',
    ]
    for h, p in zip(r.holes, P, strict=True):
        x, y = sx(p[0]), sy(p[1])
        parts.append(
            f'<circle cx="{x:.1f}" cy="{y:.1f}" r="5" fill="none" stroke="#555"><title>hole {html.escape(h.id)} planned</title></circle>'
        )
        if h.drilled_collar is not None:
            q = proj(np.array(h.drilled_collar))[0]
            tip = p + (q - p) * mag
            colour = "#1a7f37" if h.within_tolerance else "#c62828"
            parts.append(
                f'<line x1="{x:.1f}" y1="{y:.1f}" x2="{sx(tip[0]):.1f}" y2="{sy(tip[1]):.1f}" stroke="{colour}" stroke-width="1.5" marker-end="url(#arrow)"/>'
            )
            parts.append(
                f'<circle cx="{sx(tip[0]):.1f}" cy="{sy(tip[1]):.1f}" r="2.5" fill="{colour}"><title>hole {html.escape(h.id)}: e = {h.e:.3f} m</title></circle>'
            )
        parts.append(
            f'<text x="{x + 7:.1f}" y="{y - 6:.1f}" font-size="10" fill="#333">{html.escape(h.id)}</text>'
        )
    bar_m = _nice(span / 4)
    y0 = height - 22
    parts.append(
        f'<line x1="{margin}" y1="{y0}" x2="{margin + bar_m * scale:.1f}" y2="{y0}" stroke="black" stroke-width="2"/>'
    )
    parts.append(f'<text x="{margin}" y="{y0 + 14}" font-size="11">{bar_m:g} m (face)</text>')
    dev_m = _nice(max(es)) if es else bar_m
    x1 = width / 2 + 20
    parts.append(
        f'<line x1="{x1}" y1="{y0}" x2="{x1 + dev_m * mag * scale:.1f}" y2="{y0}" stroke="#c62828" stroke-width="2"/>'
    )
    parts.append(
        f'<text x="{x1}" y="{y0 + 14}" font-size="11">{dev_m * 100:g} cm deviation (arrows ×{mag:g})</text>'
    )
    parts.append("</svg>")
    return "\n".join(parts)


def histogram_svg(r: Report, width: int = 640, height: int = 220) -> str:
    es = [h.e for h in r.holes if h.e is not None]
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" width="{width}" height="{height}" role="img" aria-label="Histogram of collar deviation e">',
        f'<rect x="0" y="0" width="{width}" height="{height}" fill="white" stroke="#ccc"/>',
    ]
    if es:
        top = max(es)
        bin_m = _nice(max(top / 10, 0.001))
        n_bins = math.floor(top / bin_m) + 1
        counts = [0] * n_bins
        for e in es:
            counts[min(int(e // bin_m), n_bins - 1)] += 1
        left, bottom, plot_w, plot_h = 40, height - 30, width - 60, height - 50
        bw = plot_w / n_bins
        for i, n in enumerate(counts):
            bh = plot_h * n / max(counts)
            parts.append(
                f'<rect x="{left + i * bw:.1f}" y="{bottom - bh:.1f}" width="{bw - 2:.1f}" height="{bh:.1f}" fill="#4a77b4"><title>{i * bin_m * 100:g}–{(i + 1) * bin_m * 100:g} cm: {n}</title></rect>'
            )
            if n:
                parts.append(
                    f'<text x="{left + i * bw + bw / 2:.1f}" y="{bottom - bh - 3:.1f}" font-size="10" text-anchor="middle">{n}</text>'
                )
        for i in range(n_bins + 1):
            parts.append(
                f'<text x="{left + i * bw:.1f}" y="{bottom + 14}" font-size="10" text-anchor="middle">{i * bin_m * 100:g}</text>'
            )
        parts.append(
            f'<line x1="{left}" y1="{bottom}" x2="{left + plot_w}" y2="{bottom}" stroke="black"/>'
        )
        parts.append(
            f'<text x="{left + plot_w}" y="{bottom + 26}" font-size="11" text-anchor="end">e, cm</text>'
        )
    parts.append("</svg>")
    return "\n".join(parts)


_CSS = """
body { font: 13px/1.4 system-ui, sans-serif; margin: 24px; color: #111; }
h1 { font-size: 20px; margin: 0 0 4px; } h2 { font-size: 15px; margin: 18px 0 6px; }
table { border-collapse: collapse; } th, td { border: 1px solid #bbb; padding: 2px 6px; text-align: right; }
th { background: #eee; } td.l, th.l { text-align: left; } .no { color: #c62828; font-weight: 600; } .yes { color: #1a7f37; }
.note { color: #555; font-size: 12px; } .warn { color: #c62828; border-left: 4px solid #c62828; padding: 2px 8px; } .figs { display: flex; flex-wrap: wrap; gap: 16px; }
@media print { body { margin: 10mm; } .figs { break-inside: avoid; } tr { break-inside: avoid; } }
"""


def _row(h: HoleDeviation) -> str:
    within = (
        ""
        if h.within_tolerance is None
        else (
            '<span class="yes">yes</span>' if h.within_tolerance else '<span class="no">no</span>'
        )
    )
    dc = h.drilled_collar
    cells = [
        html.escape(h.id),
        h.type.value,
        *(_f(c) for c in h.planned_collar),
        *((_f(c) for c in dc) if dc else ("not drilled", "", "")),
        _f(h.dx),
        _f(h.dy),
        _f(h.dz),
        _f(h.e),
        _f(h.e_across),
        _f(h.e_along),
        _f(h.tolerance_m, 2),
        within,
        _f(h.angle_deviation_deg, 2),
        _f(h.depth_deviation_m),
        h.toe_source or "",
    ]
    return (
        "<tr>"
        + "".join(
            f'<td class="l">{c}</td>' if i < 2 else f"<td>{c}</td>" for i, c in enumerate(cells)
        )
        + "</tr>"
    )


def report_html(r: Report) -> str:
    s = r.summary
    title = f"Hole accuracy report: {html.escape(r.plan_name or 'plan')}"
    summary_rows = "".join(
        f"<tr><td class='l'>{k}</td><td>{v['planned']}</td><td>{v['drilled']}</td><td>{_f(v['mean_e'])}</td>"
        f"<td>{_f(v['max_e'])}</td><td>{_f(v['tolerance_m'], 2)}</td><td>{v['within_tolerance']}</td></tr>"
        for k, v in s.by_type.items()
    )
    nominal = any(h.toe_source == "nominal" for h in r.holes)
    notes = [
        "dx, dy, dz = planned − drilled collar (paper Table 4); e = √(dx² + dy² + dz²) (eq. 19); metres, "
        f"in the {html.escape(r.frame)} frame. e across = the drilled collar's distance from the planned "
        "hole axis (where the boom aimed); e along = its offset along that axis, + towards the rig "
        "(where the rock stood off the plan's face: no boom can change it); e² = e across² + e along²."
    ]
    if nominal:
        notes.append(
            "Some drilled toes are <b>nominal</b> (computed from collar, length and angles, not measured): their angle and depth deviations are estimates."
        )
    if s.not_drilled:
        notes.append(f"Not drilled: {html.escape(', '.join(s.not_drilled))}.")
    cut = (
        f'<p class="warn" id="cut-not-drilled"><b>The cut is not whole: {len(s.cut_not_drilled)} '
        f"hole(s) of the cut not drilled ({html.escape(', '.join(s.cut_not_drilled))}). Fired "
        "so, the round may not break out: drill them before the round is charged.</b></p>"
        if s.cut_not_drilled
        else ""
    )
    if s.unplanned:
        notes.append(
            f"In the survey but not in the plan (ignored): {html.escape(', '.join(s.unplanned))}."
        )
    head = "".join(
        f'<th class="l">{c}</th>' if i < 2 else f"<th>{c}</th>"
        for i, c in enumerate(
            (
                "hole",
                "type",
                "x1, m",
                "y1, m",
                "z1, m",
                "x, m",
                "y, m",
                "z, m",
                "dx, m",
                "dy, m",
                "dz, m",
                "e, m",
                "e across, m",
                "e along, m",
                "tol., m",
                "within",
                "angle °",
                "depth Δ m",
                "toe",
            )
        )
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title><style>{_CSS}</style></head>
<body>
<h1>{title}</h1>
{_record_html(r)}<div class="note">As-drilled survey: {html.escape(r.as_drilled_name or "")}</div>
<h2>Summary</h2>
{cut}<table><tr><th class="l">holes</th><th>planned</th><th>drilled</th><th>mean e, m</th><th>max e, m</th><th>std e, m</th><th>mean e across, m</th><th>max e across, m</th><th>within tolerance</th></tr>
<tr><td class="l">all</td><td>{s.planned}</td><td>{s.drilled}</td><td>{_f(s.mean_e)}</td><td>{_f(s.max_e)}</td><td>{_f(s.std_e)}</td><td>{_f(s.mean_e_across)}</td><td>{_f(s.max_e_across)}</td><td>{s.within_tolerance} of {s.drilled}</td></tr></table>
<h2>By hole type</h2>
<table><tr><th class="l">type</th><th>planned</th><th>drilled</th><th>mean e, m</th><th>max e, m</th><th>tolerance, m</th><th>within</th></tr>{summary_rows}</table>
<div class="figs"><div><h2>Face view</h2>{face_view_svg(r)}</div><div><h2>Collar deviation e</h2>{histogram_svg(r)}</div></div>
<h2>Holes</h2>
<table><tr>{head}</tr>
{"".join(_row(h) for h in r.holes)}
</table>
<p class="note">{"<br>".join(notes)}</p>
{_timings_html(r)}
</body></html>
"""


def _record_html(r: Report) -> str:
    """What the report is the record of (round, rig, who and when), as a small table."""
    if not r.record:
        return ""
    rows = "".join(
        f"<tr><th class='l'>{html.escape(k)}</th><td class='l'>{html.escape(v)}</td></tr>"
        for k, v in r.record
    )
    return f'<table class="record">{rows}</table>\n'


TIMING_PHASES = ("RETRACT", "MOVE", "APPROACH", "COLLAR", "DRILL", "RETRACT_DRILL")


def _timings_html(r: Report) -> str:
    """The round's time per hole and phase (s), with the time around drilling."""
    if not r.timings:
        return ""
    head = "".join(f"<th>{p.lower().replace('_', ' ')}</th>" for p in TIMING_PHASES)
    rows = []
    for hole, per in r.timings.items():
        cells = "".join(f"<td>{per.get(p, 0.0):.1f}</td>" for p in TIMING_PHASES)
        around = sum(v for p, v in per.items() if p not in ("COLLAR", "DRILL"))
        rows.append(f"<tr><td class='l'>{html.escape(hole)}</td>{cells}<td>{around:.1f}</td></tr>")
    return (
        "<h2>Timings</h2><table><tr><th class='l'>hole</th>"
        f"{head}<th>around drilling</th></tr>{''.join(rows)}</table>"
        '<p class="note">Seconds of the round in each phase, by hole: a hole\'s retract, move and '
        "approach lead to it, its drill retract brings the bit out of it; stops left out.</p>"
    )


def render_report(r: Report, fmt: ReportFormat) -> str:
    return {"json": report_json, "csv": report_csv, "html": report_html, "iredes": report_iredes}[
        fmt
    ](r)
