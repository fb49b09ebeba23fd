"""Newton–Raphson IK: fk∘ik over the workspace, both stop rules, and failure without exceptions."""

from __future__ import annotations

import math
import threading
import time

import modern_robotics as mr
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from controller.holes import feeder_poses, seed_estimates
from controller.kinematics import IKSettings, StopRule, fk, solve_ik, solve_ik_many
from controller.kinematics.ik import NOGIL_BATCH
from controller.rig_model import RigModel, load_rig

RIG = load_rig()
joint_vectors = st.tuples(*[st.floats(j.min, j.max) for j in RIG.joints]).map(np.array)


def _pose_close(A: np.ndarray, B: np.ndarray, pos_m: float, rot_rad: float) -> bool:
    # ‖R_A − R_B‖_F = 2√2 sin(φ/2) ≈ √2 φ for a small rotation φ between them.
    rot = np.linalg.norm(A[:3, :3] - B[:3, :3]) / math.sqrt(2)
    return bool(np.linalg.norm(A[:3, 3] - B[:3, 3]) < pos_m and rot < rot_rad)


@given(joint_vectors)
def test_fk_of_ik_is_the_target_everywhere_in_the_joint_box(q: np.ndarray) -> None:
    """Any pose the boom can take within its limits is found again from the analytic seed."""
    S, M = RIG.screws_s, RIG.M
    T = fk(S, M, q)
    seed = seed_estimates(RIG, T)[0]
    res = solve_ik(S, M, T, seed, standoff_m=RIG.standoff_m, settings=RIG.ik_settings())
    assert res.converged, res
    assert res.collar_error_m <= RIG.ik.collar_tol_m
    assert res.axis_error_rad <= RIG.ik.axis_tol_rad
    assert _pose_close(fk(S, M, res.q), T, 1e-3, 1e-3)
    assert res.reason == "converged"


@given(joint_vectors, st.floats(-0.05, 0.05))
def test_paper_twist_stop_rule(q: np.ndarray, nudge: float) -> None:
    S, M = RIG.screws_s, RIG.M
    T = fk(S, M, q)
    s = IKSettings(stop=StopRule.TWIST, eps_omega=1e-9, eps_v=1e-8)
    res = solve_ik(S, M, T, q + nudge, settings=s)
    assert res.converged
    assert res.omega_s_norm < 1e-9 and res.v_s_norm < 1e-8
    assert _pose_close(fk(S, M, res.q), T, 1e-7, 1e-8)


def test_agrees_with_modern_robotics_ikinspace(rig: RigModel) -> None:
    rng = np.random.default_rng(7)
    S, M = rig.screws_s, rig.M
    for _ in range(50):
        q = rng.uniform(rig.q_min, rig.q_max)
        T = fk(S, M, q)
        seed = q + rng.normal(0, 0.05, 6)
        ours = solve_ik(
            S, M, T, seed, settings=IKSettings(stop=StopRule.TWIST, eps_omega=1e-10, eps_v=1e-9)
        )
        ref, ok = mr.IKinSpace(S.T, M, T, seed, 1e-10, 1e-9)
        assert ok and ours.converged
        assert np.allclose(ours.q, ref, atol=1e-7)


def test_collar_tolerance_is_met_at_the_collar_not_at_the_frame(rig: RigModel) -> None:
    """The collar stop measures the point on the feed axis at the standoff, in metres."""
    S, M = rig.screws_s, rig.M
    q = np.array([0.2, 0.1, 1.2, 0.0, -0.1, -0.2])
    T = fk(S, M, q)
    loose = IKSettings(collar_tol_m=5e-3, axis_tol_rad=1e-3, roll_tol_rad=1e-2)
    res = solve_ik(S, M, T, q + 0.05, standoff_m=4.25, settings=loose)
    assert res.converged
    Tq = fk(S, M, res.q)
    collar = Tq[:3, 3] + 4.25 * Tq[:3, 0]
    assert math.isclose(
        np.linalg.norm(collar - (T[:3, 3] + 4.25 * T[:3, 0])),
        res.collar_error_m,
        rel_tol=1e-9,
        abs_tol=1e-15,
    )


def test_iteration_limit_returns_a_reason_not_an_exception(rig: RigModel) -> None:
    """Unbounded, the PoE chain (with its telescope) reaches almost any pose; joint limits are
    what make a target unreachable (see test_reach). Here the solver runs out of iterations."""
    T = np.eye(4)
    T[:3, 3] = [60.0, 0.0, 2.0]
    T[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    res = solve_ik(rig.screws_s, rig.M, T, np.zeros(6), settings=IKSettings(max_iterations=3))
    assert not res.converged
    assert res.reason == "did not converge within the iteration limit"
    assert res.iterations == 3
    assert res.collar_error_m > 1.0


def test_nan_target_is_a_numerical_failure(rig: RigModel) -> None:
    T = np.full((4, 4), np.nan)
    res = solve_ik(rig.screws_s, rig.M, T, np.zeros(6))
    assert not res.converged
    assert res.reason == "numerical failure (non-finite step)"
    assert res.iterations == 0


def test_many_matches_one_by_one(rig: RigModel) -> None:
    rng = np.random.default_rng(3)
    S, M = rig.screws_s, rig.M
    qs = rng.uniform(rig.q_min, rig.q_max, (40, 6))
    T = np.array([fk(S, M, q) for q in qs])
    seeds = seed_estimates(rig, T)
    q, it, status, _ = solve_ik_many(S, M, T, seeds, np.full(40, rig.standoff_m), rig.ik_settings())
    assert (status == 0).all()
    for h in range(40):
        one = solve_ik(S, M, T[h], seeds[h], rig.standoff_m, rig.ik_settings())
        assert np.allclose(one.q, q[h]) and one.iterations == it[h]


def test_failed_seed_falls_back_to_previous_solution(rig: RigModel) -> None:
    S, M = rig.screws_s, rig.M
    q = np.array([0.1, 0.1, 1.0, 0.0, -0.1, -0.1])
    T = np.array([fk(S, M, q), fk(S, M, q + 0.01)])
    bad_seed = np.array([np.zeros(6), np.full(6, np.nan)])
    _, _, status, _ = solve_ik_many(S, M, T, bad_seed, np.zeros(2), rig.ik_settings())
    assert list(status) == [0, 0]


def test_a_big_batch_lets_the_other_threads_run_while_it_solves(rig: RigModel) -> None:
    """From :data:`NOGIL_BATCH` targets the kernel lets go of the GIL while it runs. A ``check``
    of 2000 holes next to the rig (none reachable, most of them to the iteration limit) runs in
    the controller's Zenoh thread; holding the GIL, its kernel kept the control loop's thread
    waiting 23 ms at a stretch. A thread ticking beside one such call ticks during it (the
    batch doubled until the call lasts 20 ms, on a faster machine)."""
    rng = np.random.default_rng(5)
    settings = rig.ik_settings()

    def batch(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        collars = np.column_stack(
            [rng.uniform(2.9, 3.1, k), rng.uniform(-3, 3, k), rng.uniform(0.5, 5, k)]
        )
        standoffs = np.full(k, rig.standoff_m)
        T = feeder_poses(collars, collars + np.array([4.5, 0.0, 0.2]), standoffs)
        return T, seed_estimates(rig, T), standoffs

    solve_ik_many(rig.screws_s, rig.M, *batch(NOGIL_BATCH), settings)  # loaded, not compiled
    ticks: list[float] = []
    done = threading.Event()

    def tick() -> None:
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.0005)

    ticker = threading.Thread(target=tick)
    ticker.start()
    try:
        for k in (2000, 4000, 8000, 16000, 32000):
            T, seeds, standoffs = batch(k)
            time.sleep(0.02)
            t0 = time.perf_counter()
            solve_ik_many(rig.screws_s, rig.M, T, seeds, standoffs, settings)
            t1 = time.perf_counter()
            if t1 - t0 > 0.02:
                break
    finally:
        done.set()
        ticker.join()
    during = [t for t in ticks if t0 < t < t1]
    assert len(during) >= 3, f"{len(during)} ticks in the {(t1 - t0) * 1000:.0f} ms call of {k}"
