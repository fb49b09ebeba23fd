"""Reachability of drill holes: target pose, IK from an analytic seed, joint limits, drill stroke.

For each hole (rig frame, validated): the level-feed target pose at the nominal standoff
(:mod:`controller.holes`), Newton–Raphson IK from the analytic seed (falling back to the previous
hole's solution); on a calibrated rig the feed aimed so that the feed force bends it onto the
hole's axis (:meth:`~controller.rig_model.RigModel.aimed_axis`), and the joints that droop into that pose
(:meth:`~controller.rig_model.RigModel.unloaded`); then the rig's joint limits. A hole that fails at the nominal standoff is tried
again further back, up to the feeder telescope's reach: the telescope trades 1:1 with the standoff
along the hole axis, so a far hole the boom cannot reach may still be drilled with more feed
extension. The result names the first reason a hole cannot be drilled.

Overlapped (:func:`feed_reserve_m`), a hole is tried first ``feed_reserve_m`` farther back than
the nominal standoff, then as above: the feeder telescope's extension at contact is larger by
that, and so is what it brings the bit back out of the hole with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.holes import feeder_poses, seed_estimates
from controller.kinematics.ik import STATUS_CONVERGED, STATUS_REASONS, IKSettings, solve_ik_many
from controller.rig_model import RigModel

_LIMIT_SLACK = 1e-9
_STANDOFF_STEPS = 4


@dataclass(frozen=True, slots=True)
class HoleReach:
    """The verdict for one hole. Joints in the paper's order, rad and m."""

    id: str
    reachable: bool
    reason: str
    """``"reachable"``, or why not: IK failure, the joint over its limit, or the drill stroke."""
    joints: tuple[float, ...]
    """IK solution θ1..θ6 (the last iterate when IK did not converge)."""
    standoff_m: float
    """Distance of F_fs behind the collar at the approach pose."""
    feeder_telescope_m: float
    """Joint 7 extension at which the feeder front touches the collar."""
    iterations: int
    collar_error_m: float
    axis_error_rad: float
    length_m: float


def wrap_revolute(rig: RigModel, q: np.ndarray) -> np.ndarray:
    """Revolute joints wrapped into ``(−π, π]``; prismatic joints unchanged. ``q`` is ``(k, n)``."""
    out = np.array(q, dtype=np.float64, copy=True)
    for i, j in enumerate(rig.joints):
        if j.type == "revolute":
            out[:, i] = -((-out[:, i] + math.pi) % (2 * math.pi) - math.pi)
    return out


def limit_violation(rig: RigModel, q: np.ndarray) -> str | None:
    """The first joint outside its range, as a sentence, or ``None``."""
    for i, j in enumerate(rig.joints):
        unit = "rad" if j.type == "revolute" else "m"
        if q[i] < j.min - _LIMIT_SLACK:
            return f"{j.name} {q[i]:.3f} {unit} is below its limit {j.min:.3f} {unit}"
        if q[i] > j.max + _LIMIT_SLACK:
            return f"{j.name} {q[i]:.3f} {unit} is above its limit {j.max:.3f} {unit}"
    return None


def _solve_at(
    rig: RigModel, collars: np.ndarray, toes: np.ndarray, standoff_m: float, settings: IKSettings
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    k = collars.shape[0]
    standoffs = np.full(k, standoff_m)
    if rig.calibration is not None and any(rig.calibration.feed_tilt):
        # aim the feed so that, bent by the feed force about its front at the collar, it drills
        # along the planned axis
        lengths = np.linalg.norm(toes - collars, axis=1)
        aimed = [rig.aimed_axis(t - c, c) for c, t in zip(collars, toes, strict=True)]
        toes = collars + lengths[:, None] * np.array(aimed)
    T = feeder_poses(collars, toes, standoffs)
    seeds = seed_estimates(rig, T)
    q, it, status, err = solve_ik_many(rig.screws_s, rig.M, T, seeds, standoffs, settings)
    q = wrap_revolute(rig, q)
    if rig.calibration is not None:  # aim the drooping boom: command what droops into the pose
        q = np.array([rig.unloaded(row) for row in q])
    return q, it, status, err


def feed_reserve_m(rig: RigModel, paper_faithful: bool = False) -> float:
    """How much farther back than the nominal standoff the holes are drilled from: the rig
    file's ``control.feed_reserve_m`` with overlapped phases, 0 for the paper's Algorithm 1."""
    return 0.0 if paper_faithful else rig.control.feed_reserve_m or 0.0


def reserve_held_m(rig: RigModel, reach: HoleReach, reserve_m: float) -> float:
    """How much of the feed reserve ``reserve_m`` a hole is drilled with: its telescope's
    extension at contact beyond the approach clearance, no more than the reserve (a far hole
    drilled from farther back runs the rest of its way out in the cone about the hole only)."""
    return min(max(reach.feeder_telescope_m - rig.feeder.approach_clearance_m, 0.0), reserve_m)


def check_holes(
    rig: RigModel,
    ids: list[str],
    collars_m: np.ndarray,
    toes_m: np.ndarray,
    settings: IKSettings | None = None,
    reserve_m: float = 0.0,
) -> list[HoleReach]:
    """Reachability of every hole (rig frame); holes must already be validated. ``reserve_m``
    (:func:`feed_reserve_m`): each hole tried that much farther back first."""
    settings = settings or rig.ik_settings()
    collars = np.asarray(collars_m, dtype=np.float64).reshape(-1, 3)
    toes = np.asarray(toes_m, dtype=np.float64).reshape(-1, 3)
    k = collars.shape[0]
    lengths = np.linalg.norm(toes - collars, axis=1)
    front = rig.feeder.slew_to_front_m
    standoffs = np.linspace(rig.standoff_m, front + rig.feeder_telescope.max, _STANDOFF_STEPS)
    verdict_try = 0  # the try whose failure is the hole's reason: the nominal standoff's
    if reserve_m > 0.0:
        standoffs = np.concatenate([[rig.standoff_m + reserve_m], standoffs])
        verdict_try = 1

    # Per hole: the first standoff that works, else the verdict at the nominal standoff.
    n_joints = len(rig.joints)
    q_out = np.zeros((k, n_joints))
    it_out = np.zeros(k, dtype=np.int64)
    err_out = np.full((k, 2), np.nan)
    d_out = np.full(k, standoffs[0])
    why = [""] * k
    todo = np.arange(k)
    for n_try, d in enumerate(standoffs):
        if todo.size == 0:
            break
        q, it, status, err = _solve_at(rig, collars[todo], toes[todo], float(d), settings)
        converged = status == STATUS_CONVERGED
        outside = np.any((q < rig.q_min - _LIMIT_SLACK) | (q > rig.q_max + _LIMIT_SLACK), axis=1)
        ok = converged & ~outside
        take = ok | (n_try == verdict_try)
        idx = todo[take]
        q_out[idx] = q[take]
        it_out[idx] = it[take]
        err_out[idx] = err[take, :2]
        d_out[idx] = d
        for n in np.flatnonzero(ok).tolist():
            why[todo[n]] = ""
        if n_try == verdict_try:
            for n in np.flatnonzero(~ok).tolist():
                why[todo[n]] = (
                    f"IK {STATUS_REASONS[int(status[n])]}"
                    if not converged[n]
                    else limit_violation(rig, q[n]) or ""
                )
        todo = todo[~ok]

    stroke = rig.feeder.rock_drill_stroke_m
    for h in np.flatnonzero(lengths > stroke).tolist():
        if not why[h]:
            why[h] = f"hole is {lengths[h]:.2f} m long; the rock-drill stroke is {stroke:.2f} m"
    out = [
        HoleReach(
            id=ids[h],
            reachable=not why[h],
            reason=why[h] or "reachable",
            joints=tuple(qh),
            standoff_m=dh,
            feeder_telescope_m=dh - front,
            iterations=ith,
            collar_error_m=eh[0],
            axis_error_rad=eh[1],
            length_m=lh,
        )
        for h, (qh, ith, eh, dh, lh) in enumerate(
            zip(
                q_out.tolist(),
                it_out.tolist(),
                err_out.tolist(),
                d_out.tolist(),
                lengths.tolist(),
                strict=True,
            )
        )
    ]
    return out
