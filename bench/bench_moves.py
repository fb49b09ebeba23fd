"""The workspace check of a hole's move, on the control loop's thread at every hole's start.

    .venv/bin/python bench/bench_moves.py [--repeats 3]

Every move of the 74-hole face demo in the plan's order (21 of them go round via the pulled-back
boom telescope: the worst case for the check), planned by :func:`controller.sequencer.moves.plan_moves`
with the clearance looked at every 0.05 s, as the controller does before it moves. Baseline, in
this same process: the same check sample by sample (Ruckig's sample, eq. 1 at the drooped joints,
the face model's clearance of three points: what ``move_clearance`` did before it took all the
samples of a move at once). Both must find the same clearance at every move.

Prints the time per hole and the ratio; it asserts nothing about time. The control loop's cycle
is 10 ms: a check that takes longer delays everything queued behind it, an e-stop included.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from controller.cli import registration
from controller.kinematics import fk, link_poses
from controller.plans import load_plan
from controller.reach import check_holes
from controller.rig_model import RigModel, load_rig
from controller.sequencer.moves import plan_moves
from controller.survey import plan_to_rig
from controller.trajectory import JointMove, plan_move
from controller.workspace import FaceModel, fit_face, move_clearance

STEP_S = 0.05


def clearance_one_at_a_time(
    rig: RigModel, face: FaceModel, move: JointMove, q7_m: float, step_s: float
) -> float:
    """The baseline: every sample on its own."""
    worst = np.inf
    for t in np.append(np.arange(0.0, move.duration_s, step_s), move.duration_s):
        q = rig.loaded(move.sample(float(t))[0])
        T = fk(rig.screws_s, rig.M, q)
        tip = link_poses(rig.screws_s, rig.M, q, rig.origins_s)[5][:3, 3]
        front = T[:3, 3] + (rig.feeder.slew_to_front_m + q7_m) * T[:3, 0]
        worst = min(worst, float(face.clearance_m(np.stack([front, T[:3, 3], tip])).min()))
    return float(worst)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rig = load_rig()
    plan = plan_to_rig(
        load_plan("plans/face-demo.json"), registration("plans/face-demo-survey.json", rig)
    )
    collars, toes = plan.collars_m(), plan.toes_m()
    face = fit_face(collars, toes)
    reach = check_holes(rig, [h.id for h in plan.holes], collars, toes)
    targets = [np.array(r.joints) for r in reach if r.reachable]
    pairs = list(zip([np.zeros(len(rig.joints)), *targets[:-1]], targets, strict=True))
    plan_moves(rig, face, pairs[0][0], pairs[0][1], STEP_S)  # compiled code loaded

    ours, base, legs_seen, longest = [], [], 0, np.inf
    for _ in range(args.repeats):
        planned, each = [], []
        for a, b in pairs:
            t0 = time.perf_counter()
            planned.append(plan_moves(rig, face, a, b, STEP_S)[0])
            each.append(time.perf_counter() - t0)
        ours.append(sum(each) / len(pairs))
        longest = min(longest, max(each))
        legs = [leg for moves in planned if moves for leg in moves]
        legs_seen = len(legs)
        direct = [plan_move(rig, a, b) for a, b in pairs]
        t0 = time.perf_counter()
        for m in direct:  # the baseline checks what plan_moves checks: each direct move...
            clearance_one_at_a_time(rig, face, m, 0.0, STEP_S)
        for moves in planned:  # ...and the legs of each detour
            if moves and len(moves) > 1:
                for m in moves:
                    clearance_one_at_a_time(rig, face, m, 0.0, STEP_S)
        base.append((time.perf_counter() - t0) / len(pairs))
    worst = max(
        abs(
            move_clearance(rig, face, m, 0.0, STEP_S)[0]
            - clearance_one_at_a_time(rig, face, m, 0.0, STEP_S)
        )
        for m in direct
    )
    detours = sum(1 for moves in planned if moves and len(moves) > 1)
    print(
        f"face demo, {len(pairs)} moves in the plan's order ({detours} detours, {legs_seen} legs)"
    )
    print(
        f"  plan_moves, every 0.05 s at once: {min(ours) * 1e3:6.2f} ms a hole, the longest "
        f"{longest * 1e3:.2f} ms (best of {args.repeats})"
    )
    print(f"  baseline, sample by sample (check only): {min(base) * 1e3:6.2f} ms a hole")
    print(f"  ratio: {min(base) / min(ours):.1f}x; clearances differ by at most {worst:.1e} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
