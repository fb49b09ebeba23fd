"""The workspace check of a hole's move, on the control loop's thread at every hole's start.

    .venv/bin/python bench/bench_moves.py [--repeats 3] [--rig var/calibrated-rig.toml]

Every move of the 74-hole face demo in the plan's order (21 of them go round via the pulled-back
boom telescope: the worst case for the check): every move :func:`controller.sequencer.moves.plan_moves`
checks (each direct one, then each leg of a detour), the clearance looked at every 0.05 s, as
the controller does before it moves. Baseline, in this same process: the check as it was before
it took all the samples of a move at once, sample by sample (its own copies of the old sample
and droop, eq. 1, the face model's clearance of three points). Both must find the same clearance
at every move (exit 1 if not). Then a hole's whole ``plan_moves`` (Ruckig's plans included).

Prints the time per hole and the ratio; it asserts nothing about time. The control loop's cycle
is 10 ms: a check that takes longer delays everything queued behind it, an e-stop included.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from controller.cli import registration
from controller.errors import TrajectoryError
from controller.kinematics import fk, link_poses
from controller.plans import load_plan
from controller.reach import check_holes
from controller.rig_model import RigModel, load_rig
from controller.sequencer.moves import plan_moves
from controller.survey import plan_to_rig
from controller.trajectory import JointMove, plan_move
from controller.workspace import FaceModel, fit_face, move_clearance

STEP_S = 0.05


def _old_sample(move: JointMove, t_s: float) -> np.ndarray:
    """The baseline's sample: ``JointMove.sample`` as it was, one time, its limits checked."""
    t = min(max(t_s, 0.0), move.duration_s)
    pos, vel, _ = move.trajectory.at_time(t)
    q, v = np.asarray(pos), np.asarray(vel)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
        raise TrajectoryError(f"non-finite trajectory sample at t = {t:.3f} s")
    bad = np.flatnonzero(
        (q < move.q_min - 1e-6)
        | (q > move.q_max + 1e-6)
        | (np.abs(v) > move.v_max * (1 + 1e-6) + 1e-6)
    )
    if bad.size:
        raise TrajectoryError(
            f"trajectory sample at t = {t:.3f} s breaks joint {bad[0] + 1}'s limits"
        )
    return q


def _old_loaded(rig: RigModel, q: np.ndarray) -> np.ndarray:
    """The baseline's droop: ``RigModel.loaded`` as it was, on one joint vector (math.cos)."""
    out = np.array(q, dtype=np.float64)
    if rig.calibration is not None:
        c = rig.calibration.droop
        length = rig.boom_length_m + float(out[2])
        level = math.cos(float(out[1]) + float(out[4]))
        out[1] += (c[0] * length + c[1] * length * length) * math.cos(float(out[1])) + c[2] * level
        out[4] += c[3] * level
    return out


def clearance_one_at_a_time(
    rig: RigModel, face: FaceModel, move: JointMove, q7_m: float, step_s: float
) -> float:
    """The baseline: ``move_clearance`` as it was, every sample on its own."""
    worst = np.inf
    for t in np.append(np.arange(0.0, move.duration_s, step_s), move.duration_s):
        q = _old_loaded(rig, _old_sample(move, float(t)))
        T = fk(rig.screws_s, rig.M, q)
        tip = link_poses(rig.screws_s, rig.M, q, rig.origins_s)[5][:3, 3]
        front = T[:3, 3] + (rig.feeder.slew_to_front_m + q7_m) * T[:3, 0]
        worst = min(worst, float(face.clearance_m(np.stack([front, T[:3, 3], tip])).min()))
    return float(worst)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rig", default=None, help="a calibrated rig file (its droop in the check)")
    args = ap.parse_args()
    rig = load_rig(args.rig)
    plan = plan_to_rig(
        load_plan("plans/face-demo.json"), registration("plans/face-demo-survey.json", rig)
    )
    collars, toes = plan.collars_m(), plan.toes_m()
    face = fit_face(collars, toes)
    reach = check_holes(rig, [h.id for h in plan.holes], collars, toes)
    targets = [np.array(r.joints) for r in reach if r.reachable]
    pairs = list(zip([np.zeros(len(rig.joints)), *targets[:-1]], targets, strict=True))
    plan_moves(rig, face, pairs[0][0], pairs[0][1], STEP_S)  # compiled code loaded

    planned = [plan_moves(rig, face, a, b, STEP_S)[0] for a, b in pairs]
    # what plan_moves checks: each direct move, then the legs of each detour
    checked = [plan_move(rig, a, b) for a, b in pairs]
    checked += [m for moves in planned if moves and len(moves) > 1 for m in moves]
    ours, base, whole, longest = [], [], [], np.inf
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        new = [move_clearance(rig, face, m, 0.0, STEP_S)[0] for m in checked]
        ours.append((time.perf_counter() - t0) / len(pairs))
        t0 = time.perf_counter()
        old = [clearance_one_at_a_time(rig, face, m, 0.0, STEP_S) for m in checked]
        base.append((time.perf_counter() - t0) / len(pairs))
        each = []
        for a, b in pairs:  # the whole of a hole's start: Ruckig's plans and the checks
            t0 = time.perf_counter()
            plan_moves(rig, face, a, b, STEP_S)
            each.append(time.perf_counter() - t0)
        whole.append(sum(each) / len(pairs))
        longest = min(longest, max(each))
    same = all(x == y or abs(x - y) <= 1e-12 for x, y in zip(new, old, strict=True))  # inf too
    differ = max((abs(x - y) for x, y in zip(new, old, strict=True) if x != y), default=0.0)
    detours = sum(1 for moves in planned if moves and len(moves) > 1)
    print(f"{rig.name}, face demo: {len(pairs)} moves in the plan's order ({detours} detours round")
    print(f"  the face), {len(checked)} moves checked (best of {args.repeats}, per hole):")
    print(f"  the check, all samples at once: {min(ours) * 1e3:6.2f} ms")
    print(f"  baseline, the check as it was, sample by sample: {min(base) * 1e3:6.2f} ms")
    print(f"  ratio: {min(base) / min(ours):.1f}x; the clearances differ by at most {differ:.1e} m")
    print(
        f"  a hole's whole plan_moves (Ruckig and the checks): {min(whole) * 1e3:.2f} ms, the "
        f"longest {longest * 1e3:.2f} ms"
    )
    if not same:
        print("  the clearances differ: the check is not the baseline's")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
