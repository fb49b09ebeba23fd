"""IK benchmark: our Newton–Raphson solver against modern_robotics and roboticstoolbox, one run.

    .venv/bin/python bench/bench_ik.py [--targets 3000] [--seed 1]

Every solver gets the same reachable targets (FK of joint vectors drawn uniformly inside the
rig's limits) and the same seeds (our analytic estimate, :func:`controller.holes.seed_estimates`),
and the same stop rule where it has one (the paper's ε_ω = 1e-6 rad, ε_v = 1e-5 m on the space
twist). A solve counts as converged only if FK of its answer is within 0.1 mm and 0.1 mrad of the
target, whatever the solver says. Then a 200-hole face plan: our whole ``check_holes`` (target
poses, seeds, IK, limits, records) against hole-by-hole IK with the others.

Prints ratios against the baselines measured in this same process; it asserts nothing about time.
Issue 2's targets: median ≤ 25 µs per solve, ≥ 100× modern_robotics, 100 % convergence, and the
200-hole plan checked in < 2 ms.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from controller.holes import feeder_poses, seed_estimates
from controller.kinematics import IKSettings, StopRule, fk, solve_ik, solve_ik_many
from controller.reach import check_holes
from controller.rig_model import RigModel, load_rig
from controller.urdf import TOOL_LINK, to_urdf

EPS_OMEGA, EPS_V = 1e-6, 1e-5
Solver = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _verified(rig: RigModel, q: np.ndarray, T: np.ndarray) -> bool:
    if not np.all(np.isfinite(q)):
        return False
    A = fk(rig.screws_s, rig.M, q)
    rot = np.linalg.norm(A[:3, :3] - T[:3, :3]) / math.sqrt(2)
    return bool(np.linalg.norm(A[:3, 3] - T[:3, 3]) < 1e-4 and rot < 1e-4)


def _time_each(solver: Solver, targets: np.ndarray, seeds: np.ndarray, rig: RigModel) -> dict:
    for i in range(min(20, len(targets))):  # warm-up (JIT, caches)
        solver(targets[i], seeds[i])
    times = np.empty(len(targets))
    ok = 0
    for i in range(len(targets)):
        t0 = time.perf_counter_ns()
        q = solver(targets[i], seeds[i])
        times[i] = (time.perf_counter_ns() - t0) / 1e3
        ok += _verified(rig, q, targets[i])
    return {
        "median": float(np.median(times)),
        "p99": float(np.percentile(times, 99)),
        "converged": ok / len(targets),
    }


def face_plan(n_rows: int = 10, n_cols: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """A 200-hole face 10.4–11.2 m ahead: 20 columns over y ∈ [−2.2, 3.6] m, 10 rows over
    z ∈ [0.7, 3.6] m, 4.5 m holes with up to 5° of look-out at the edges."""
    rng = np.random.default_rng(5)
    ys = np.linspace(-2.2, 3.6, n_cols)
    zs = np.linspace(0.7, 3.6, n_rows)
    Y, Z = np.meshgrid(ys, zs)
    Y, Z = Y.ravel(), Z.ravel()
    X = 10.8 + rng.uniform(-0.4, 0.4, Y.size)
    yaw = np.radians(5.0) * (Y - 0.7) / 2.9
    pitch = np.radians(5.0) * (Z - 2.15) / 1.45
    d = np.stack([np.cos(yaw) * np.cos(pitch), np.sin(yaw), np.sin(pitch)], axis=1)
    collars = np.stack([X, Y, Z], axis=1)
    return collars, collars + 4.5 * d


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--targets", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rig = load_rig()
    S, M = rig.screws_s, rig.M
    rng = np.random.default_rng(args.seed)
    q_true = rng.uniform(rig.q_min, rig.q_max, (args.targets, 6))
    targets = np.array([fk(S, M, q) for q in q_true])
    seeds = seed_estimates(rig, targets)
    twist = IKSettings(stop=StopRule.TWIST, eps_omega=EPS_OMEGA, eps_v=EPS_V)
    collar = rig.ik_settings()

    solvers: dict[str, Solver] = {
        "jumbo solve_ik, paper twist stop": lambda T, q0: (
            solve_ik(S, M, T, q0, rig.standoff_m, twist).q
        ),
        "jumbo solve_ik, collar stop (default)": lambda T, q0: (
            solve_ik(S, M, T, q0, rig.standoff_m, collar).q
        ),
    }
    import modern_robotics as mr

    Slist = np.array(S).T.copy()
    Mc = np.array(M)
    solvers["modern_robotics IKinSpace (pure Python)"] = lambda T, q0: mr.IKinSpace(
        Slist, Mc, T, q0, EPS_OMEGA, EPS_V
    )[0]
    try:
        import warnings

        import roboticstoolbox as rtb

        with tempfile.TemporaryDirectory() as d, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            path = Path(d) / "rig.urdf"
            path.write_text(to_urdf(rig))
            ets = rtb.Robot.URDF(str(path)).ets(end=TOOL_LINK)
        solvers["roboticstoolbox ik_LM (C++)"] = lambda T, q0: np.asarray(
            ets.ik_LM(T, q0=q0, ilimit=50, slimit=1, tol=1e-10, joint_limits=False)[0]
        )
    except Exception as exc:  # optional baseline: say why it is missing
        print(f"roboticstoolbox not available ({exc}); skipping that baseline")

    print(
        f"IK: {args.targets} reachable targets uniform in the ZETA X joint box, seed = analytic estimate"
    )
    print(f"{'solver':<42}{'median µs':>10}{'p99 µs':>10}{'converged':>11}")
    res = {}
    for name, fn in solvers.items():
        res[name] = r = _time_each(fn, targets, seeds, rig)
        print(f"{name:<42}{r['median']:>10.1f}{r['p99']:>10.1f}{r['converged'] * 100:>10.2f}%")

    standoffs = np.full(args.targets, rig.standoff_m)
    solve_ik_many(S, M, targets[:10], seeds[:10], standoffs[:10], collar)
    t0 = time.perf_counter()
    qs, _, _, _ = solve_ik_many(S, M, targets, seeds, standoffs, collar)
    many_us = (time.perf_counter() - t0) / args.targets * 1e6
    many_ok = np.mean([_verified(rig, q, T) for q, T in zip(qs, targets, strict=True)])
    print(
        f"{'jumbo solve_ik_many, amortised per target':<42}{many_us:>10.1f}{'':>10}{many_ok * 100:>10.2f}%"
    )

    ours = res["jumbo solve_ik, paper twist stop"]["median"]
    print("\nratios (baseline median / ours, same stop rule):")
    for name, r in res.items():
        if not name.startswith("jumbo"):
            print(f"  {name:<40} {r['median'] / ours:8.1f}x")

    # The 200-hole plan.
    collars, toes = face_plan()
    ids = [str(i + 1) for i in range(len(collars))]
    verdicts = check_holes(rig, ids, collars, toes)
    n_ok = sum(v.reachable for v in verdicts)
    runs = []
    for _ in range(30):
        t0 = time.perf_counter()
        check_holes(rig, ids, collars, toes)
        runs.append(time.perf_counter() - t0)
    plan_ms = float(np.median(runs)) * 1e3
    T_plan = feeder_poses(collars, toes, np.full(len(collars), rig.standoff_m))
    seeds_plan = seed_estimates(rig, T_plan)
    print(f"\n200-hole face plan: {n_ok} of {len(collars)} reachable")
    print(f"  {'jumbo check_holes (poses, seeds, IK, limits, records)':<56}{plan_ms:8.3f} ms")
    for name, fn in solvers.items():
        if name.startswith("jumbo"):
            continue
        t0 = time.perf_counter()
        for T, q0 in zip(T_plan, seeds_plan, strict=True):
            fn(T, q0)
        ms = (time.perf_counter() - t0) * 1e3
        print(f"  {name + ', IK only, hole by hole':<56}{ms:8.3f} ms  ({ms / plan_ms:.1f}x ours)")

    mr_ratio = res["modern_robotics IKinSpace (pure Python)"]["median"] / ours
    conv = min(r["converged"] for n, r in res.items() if n.startswith("jumbo"))
    print("\nissue 2 targets:")
    print(f"  single solve median {ours:.1f} µs (≤ 25 µs): {'met' if ours <= 25 else 'NOT met'}")
    print(
        f"  vs modern_robotics {mr_ratio:.0f}x (≥ 100x): {'met' if mr_ratio >= 100 else 'NOT met'}"
    )
    print(f"  convergence {conv * 100:.2f} % (100 %): {'met' if conv == 1.0 else 'NOT met'}")
    print(f"  200-hole plan {plan_ms:.3f} ms (< 2 ms): {'met' if plan_ms < 2 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
