"""Cycle-time benchmark: the overlapped, sequenced controller against the paper-faithful one
(plan order, strictly sequential Algorithm 1, no face scan), side by side on the same simulated
machine, face and seed. One run; prints, asserts nothing.

    .venv/bin/python bench/bench_cycle.py [--seeds 3] [--rig var/calibrated-rig.toml] [--full-face]

Per plan and seed: the time around drilling per hole (simulated round time less the time the bit
spends collaring or drilling in rock, over the holes drilled), its ratio against the baseline
(target ≤ 0.65), the controller's predicted round time against the simulated one (target within
5 %), mean e (the simulator's as-drilled truth), skips and faults. Drilling is the rock's:
``--full-face`` runs the 74-hole face on soft rock (0.5 m/s) so that it takes minutes; the time
around drilling does not depend on the rock.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from controller.cli import registration
from controller.plans import Plan, load_plan
from controller.plans.asdrilled import validate_as_drilled
from controller.reach import check_holes
from controller.report import build_report
from controller.rig_model import RigModel, load_rig
from controller.sequencing import in_order, move_time_s, order_holes, path_cost, sequence_plan
from controller.survey import plan_to_rig
from controller.timing import round_time
from controller.wire import EventKind
from jumbo.localround import LocalRound
from sim.params import SimParams, load_params


def one(
    rig: RigModel, plan: Plan, seed: int, paper: bool, params: SimParams, face: str = "rough"
) -> dict[str, Any]:
    seq = sequence_plan(rig, plan, "plan" if paper else "optimal", paper_faithful=paper)
    ordered = in_order(plan, seq.ids)
    scan = None if paper else Path(tempfile.mkdtemp()) / "scan.ply"
    lr = LocalRound(rig, ordered, face, seed, params, scan_file=scan, paper_faithful=paper)
    try:
        res = lr.run()
    finally:
        lr.close()
    t = round_time(res.events, len(res.drilled))
    started = next(e for e in res.events if e["kind"] == EventKind.ROUND_STARTED)
    rep = build_report(ordered, validate_as_drilled(res.as_drilled, "sim"))
    return {
        "status": res.status,
        "nd": t.non_drilling_s_per_hole or np.nan,
        "round_s": t.round_s,
        "predicted_s": started["predicted_s"],
        "mean_e": rep.summary.mean_e or np.nan,
        "skipped": len(res.skipped),
        "faults": sum(e["kind"] == EventKind.FAULT for e in res.events),
        "moves_s": seq.move_s,
        "dragged_s": lr.sim.bit_dragged_s,
        "phase_s": {k: v / max(len(res.drilled), 1) for k, v in t.phase_s.items()},
    }


def sequencing_150() -> None:
    """A 150-hole face (15 × 10 grid, 8 cut, 42 contour): the solve time, and the move time
    against two baselines in this process, the grid's row-by-row order and nearest neighbour."""
    rig = load_rig()
    rng = np.random.default_rng(7)
    n = 150
    xs, zs = np.meshgrid(np.linspace(-2.6, 2.6, 15), np.linspace(0.8, 4.4, 10))
    collars = np.column_stack(
        [rng.uniform(10.9, 11.1, n), xs.ravel() + rng.normal(0, 0.03, n), zs.ravel()]
    )
    toes = collars + np.array([4.5, 0.0, 0.2])
    ranks = [0] * 8 + [1] * 100 + [2] * 42
    reach = check_holes(rig, [str(i) for i in range(n)], collars, toes)
    q = np.array([r.joints for r in reach])
    cost = move_time_s(rig, q[:, None, :], q[None, :, :])
    start = move_time_s(rig, np.zeros(6), q)
    t0 = time.perf_counter()
    best = order_holes(cost, start, ranks)
    solve_s = time.perf_counter() - t0
    rows = order_holes(cost, start, ranks, "plan")
    near, left, at = [], set(range(n)), None
    for level in (0, 1, 2):
        left_l = {i for i in left if ranks[i] == level}
        while left_l:
            c = start if at is None else cost[at]
            at = min(left_l, key=lambda i: c[i])
            near.append(at)
            left_l.discard(at)
    near_s = path_cost(cost, start, near)
    print(
        f"sequencing, 150 holes, 3 ranks: {best.method} {best.move_s:.1f} s of moves in "
        f"{solve_s:.2f} s (target < 1 s); row by row {rows.move_s:.1f} s (ratio "
        f"{best.move_s / rows.move_s:.3f}); nearest neighbour {near_s:.1f} s (ratio "
        f"{best.move_s / near_s:.3f})"
    )


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--rig", default=None, help="a calibrated rig file (default: the drawing)")
    ap.add_argument("--full-face", action="store_true", help="also the 74-hole face (minutes)")
    ap.add_argument("--full-face-only", action="store_true", help="only the 74-hole face")
    args = ap.parse_args()
    if not args.full_face_only:
        sequencing_150()
    rig = load_rig(Path(args.rig) if args.rig else None)
    # the paper's two plans on the faces the paper drilled them on: Trælen rough, Flekkefjord
    # smooth (tests/jumbo/test_round.py); the full face rough
    paper_plans = [
        ("traelen", load_plan("plans/traelen.json"), load_params(), "rough"),
        ("flekkefjord", load_plan("plans/flekkefjord.json"), load_params(), "smooth"),
    ]
    plans: list[tuple[str, Plan, SimParams, str]] = [] if args.full_face_only else paper_plans
    if args.full_face or args.full_face_only:
        face = plan_to_rig(
            load_plan("plans/face-demo.json"), registration("plans/face-demo-survey.json", rig)
        )
        plans.append(("face-demo (soft rock)", face, load_params().in_rock(0.5), "rough"))
    print(f"rig: {rig.name}{' calibrated' if rig.calibration else ' (drawing)'}")
    for name, plan, params, surface in plans:
        print(f"{name}, {len(plan.holes)} holes, {surface} face")
        # the site tells the controller its rock (the rig file's expected penetration)
        pen = params.rock_drill.penetration_m_s
        control = rig.control.model_copy(update={"expected_penetration_m_s": pen})
        rig_here = rig.model_copy(update={"control": control})
        ratios, pred = [], []
        for s in range(1, args.seeds + 1):
            t0 = time.perf_counter()
            base = one(rig_here, plan, s, True, params, surface)
            new = one(rig_here, plan, s, False, params, surface)
            ratio = new["nd"] / base["nd"]
            ratios.append(ratio)
            for mode, r in (("paper-faithful", base), ("overlapped", new)):
                err = r["predicted_s"] / r["round_s"] - 1
                pred.append(abs(err))
                phases = ", ".join(f"{k} {v:.1f}" for k, v in r["phase_s"].items())
                print(
                    f"  seed {s} {mode:14s} {r['status']:4s} around drilling {r['nd']:5.2f} s/hole "
                    f"(moves planned {r['moves_s']:6.1f} s; {phases}); round {r['round_s']:7.1f} s, "
                    f"predicted {r['predicted_s']:7.1f} s ({err * 100:+.1f} %); mean e "
                    f"{r['mean_e'] * 100:.2f} cm; skipped {r['skipped']}, faults {r['faults']}, "
                    f"bit dragged {r['dragged_s']:.2f} s"
                )
            print(
                f"  seed {s}: ratio overlapped / paper-faithful {ratio:.3f} ({time.perf_counter() - t0:.0f} s wall)"
            )
        print(
            f"  over {args.seeds} seeds: ratio {np.mean(ratios):.3f} (max {np.max(ratios):.3f}; "
            f"target ≤ 0.65); prediction error max {np.max(pred) * 100:.1f} % (target ≤ 5 %)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
