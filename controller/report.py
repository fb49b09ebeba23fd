"""The hole accuracy report (paper Tables 4–5): planned against drilled, hole by hole.

Per hole, with the paper's sign (planned minus drilled, Table 4)::

    (dx, dy, dz) = (x1, y1, z1) − (x, y, z),     e = √(dx² + dy² + dz²)     (eq. 19)

split along the planned hole's unit axis â (collar to toe) into what the boom's aim decides and
what the rock decides::

    e_along = d · â                  (the rock's standoff from the plan's face, + nearer the rig)
    e_across = ‖d − e_along â‖       (the collar off the planned axis; e² = e_across² + e_along²)

and, where the drilled toe is known, the angle between planned and drilled hole axes and the depth
deviation (drilled length − planned length). A drilled toe is ``measured`` or ``nominal``; a
nominal toe is computed, not surveyed, and the report labels it so.

Summary: mean, max and sample standard deviation of ``e`` over drilled holes, how many are
within their hole type's collar tolerance (:data:`DEFAULT_TOLERANCES_M`), and the holes of the
cut not drilled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controller.errors import JumboError
from controller.plans.asdrilled import AsDrilled
from controller.plans.model import CUT_TYPES, HoleType, Plan
from controller.tolerance import DEFAULT_TOLERANCES_M, along_across


@dataclass(frozen=True)
class HoleDeviation:
    id: str
    type: HoleType
    planned_collar: tuple[float, float, float]
    planned_toe: tuple[float, float, float]
    drilled_collar: tuple[float, float, float] | None
    drilled_toe: tuple[float, float, float] | None
    toe_source: str | None
    dx: float | None
    dy: float | None
    dz: float | None
    e: float | None
    tolerance_m: float
    within_tolerance: bool | None
    angle_deviation_deg: float | None
    depth_deviation_m: float | None
    e_across: float | None = None
    """The collar's distance from the planned hole axis, m: where the boom aimed."""
    e_along: float | None = None
    """The collar's offset along the planned axis, m (+ towards the rig): where the rock was."""

    def to_json(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["type"] = self.type.value
        return d


@dataclass(frozen=True)
class Summary:
    planned: int
    drilled: int
    not_drilled: tuple[str, ...]
    unplanned: tuple[str, ...]
    mean_e: float | None
    max_e: float | None
    std_e: float | None
    within_tolerance: int
    by_type: dict[str, dict[str, Any]] = field(default_factory=dict)
    mean_e_across: float | None = None
    max_e_across: float | None = None
    cut_not_drilled: tuple[str, ...] = ()
    """The holes of the cut (:data:`~controller.plans.model.CUT_TYPES`) not drilled, for
    whatever reason (left out, skipped, the round ended): fired so, the round may not break
    out."""


@dataclass(frozen=True)
class Report:
    plan_name: str
    as_drilled_name: str
    frame: str
    tolerances_m: dict[HoleType, float]
    holes: tuple[HoleDeviation, ...]
    summary: Summary
    timings: dict[str, dict[str, float]] = field(default_factory=dict)
    """Per hole, the seconds of each phase of the round that drilled it
    (:func:`controller.timing.hole_phase_s`); empty when the report has no round's events."""
    drilled_order: tuple[str, ...] = ()
    """The hole ids in the order the round drilled them (its events); empty when the report
    has no round's events (the plan's order is then all there is)."""
    record: tuple[tuple[str, str], ...] = ()
    """What the report is the record of, as (label, value) in order: the round, its rig, who
    created and approved it and when, the source of the as-drilled collars; empty for a report
    of a plan and a survey alone."""

    def to_json(self) -> dict[str, Any]:
        s = self.summary
        return {
            "plan": self.plan_name,
            "as_drilled": self.as_drilled_name,
            "frame": self.frame,
            "sign": "planned minus drilled (paper Table 4, eq. 19)",
            "tolerances_m": {k.value: v for k, v in self.tolerances_m.items()},
            "holes": [h.to_json() for h in self.holes],
            "summary": {
                "planned": s.planned,
                "drilled": s.drilled,
                "not_drilled": list(s.not_drilled),
                "cut_not_drilled": list(s.cut_not_drilled),
                "unplanned": list(s.unplanned),
                "mean_e": s.mean_e,
                "max_e": s.max_e,
                "std_e": s.std_e,
                "within_tolerance": s.within_tolerance,
                "mean_e_across": s.mean_e_across,
                "max_e_across": s.max_e_across,
                "by_type": s.by_type,
            },
            "timings": self.timings,
            "record": dict(self.record),
        }


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b)))


def _stats(e: list[float]) -> tuple[float | None, float | None, float | None]:
    if not e:
        return None, None, None
    arr = np.array(e)
    return float(arr.mean()), float(arr.max()), float(arr.std(ddof=1)) if len(arr) > 1 else 0.0


def build_report(
    plan: Plan, drilled: AsDrilled, tolerances_m: dict[HoleType, float] | None = None
) -> Report:
    """Compare a plan with an as-drilled survey in the same frame."""
    if plan.frame != drilled.frame:
        raise JumboError(
            f"the plan is in the {plan.frame} frame and the as-drilled survey in the {drilled.frame} frame; register the plan first (--survey)"
        )
    tol = dict(DEFAULT_TOLERANCES_M) | dict(tolerances_m or {})
    by_id = drilled.by_id()
    planned_ids = {h.id for h in plan.holes}
    holes = []
    for h in plan.holes:
        d = by_id.get(h.id)
        t = tol[h.type]
        if d is None:
            holes.append(
                HoleDeviation(
                    h.id,
                    h.type,
                    h.collar,
                    h.toe,
                    None,
                    None,
                    None,
                    None,
                    None,
                    None,
                    None,
                    t,
                    None,
                    None,
                    None,
                )
            )
            continue
        delta = np.array(h.collar) - np.array(d.collar)
        e = float(np.linalg.norm(delta))
        along, across = along_across(delta, h.collar, h.toe)
        angle = depth = None
        if d.toe is not None:
            ap = np.array(h.toe) - np.array(h.collar)
            ad = np.array(d.toe) - np.array(d.collar)
            angle = _angle_deg(ap, ad)
            depth = float(np.linalg.norm(ad) - np.linalg.norm(ap))
        holes.append(
            HoleDeviation(
                h.id,
                h.type,
                h.collar,
                h.toe,
                d.collar,
                d.toe,
                d.toe_source,
                float(delta[0]),
                float(delta[1]),
                float(delta[2]),
                e,
                t,
                e <= t,
                angle,
                depth,
                across,
                along,
            )
        )
    drilled_e = [h.e for h in holes if h.e is not None]
    mean, mx, std = _stats(drilled_e)
    across_mean, across_max, _ = _stats([h.e_across for h in holes if h.e_across is not None])
    by_type: dict[str, dict[str, Any]] = {}
    for kind in HoleType:
        es = [h.e for h in holes if h.type == kind and h.e is not None]
        n_kind = sum(h.type == kind for h in holes)
        if n_kind:
            m, x, sd = _stats(es)
            by_type[kind.value] = {
                "planned": n_kind,
                "drilled": len(es),
                "mean_e": m,
                "max_e": x,
                "std_e": sd,
                "tolerance_m": tol[kind],
                "within_tolerance": sum(e <= tol[kind] for e in es),
            }
    summary = Summary(
        planned=len(plan.holes),
        drilled=len(drilled_e),
        not_drilled=tuple(h.id for h in holes if h.e is None),
        unplanned=tuple(d.id for d in drilled.holes if d.id not in planned_ids),
        mean_e=mean,
        max_e=mx,
        std_e=std,
        within_tolerance=sum(bool(h.within_tolerance) for h in holes),
        by_type=by_type,
        mean_e_across=across_mean,
        max_e_across=across_max,
        cut_not_drilled=tuple(h.id for h in holes if h.e is None and h.type in CUT_TYPES),
    )
    return Report(plan.name, drilled.name, plan.frame, tol, tuple(holes), summary)
