"""The drilling order: move times against Ruckig, Held-Karp against brute force, OR-Tools against
Held-Karp, precedences kept, and the order reported by ``jumbo plan check``."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import controller.sequencing as sequencing
from controller.cli import registration
from controller.plans import load_plan
from controller.reach import check_holes
from controller.rig_model import load_rig
from controller.sequencing import (
    DEFAULT_RANKS,
    held_karp,
    in_order,
    move_time_s,
    order_holes,
    parse_ranks,
    path_cost,
    sequence_plan,
)
from controller.survey import plan_to_rig
from controller.trajectory import plan_move
from tests.conftest import PLANS, ROOT

RIG = load_rig()
unit = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(unit, min_size=6, max_size=6), st.lists(unit, min_size=6, max_size=6), unit)
def test_move_time_is_ruckigs_synchronised_duration(
    a: list[float], b: list[float], s: float
) -> None:
    """The closed form (the slowest joint's jerk-limited time) is Ruckig's rest-to-rest duration,
    from moves of micro-radians to the whole range."""
    span = RIG.q_max - RIG.q_min
    q_a = RIG.q_min + np.array(a) * span
    q_b = q_a + (RIG.q_min + np.array(b) * span - q_a) * s**3  # s³: micro-moves too
    # a move of under 1e-12 rad (s³ of a tiny s: float noise) is no move to Ruckig, while the
    # closed form's jerk-limited time for it is microseconds (4 ∛(d / 2j)): 10 µs allowed there
    noise = float(np.abs(q_b - q_a).max()) < 1e-12
    assert float(move_time_s(RIG, q_a, q_b)) == pytest.approx(
        plan_move(RIG, q_a, q_b).duration_s, abs=1e-5 if noise else 1e-6
    )


def _brute_force(cost: np.ndarray, start: np.ndarray, ranks: list[int]) -> float:
    n = len(start)
    best = np.inf
    for perm in itertools.permutations(range(n)):
        if all(ranks[a] <= ranks[b] for a, b in itertools.pairwise(perm)):
            best = min(best, path_cost(cost, start, perm))
    return best


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 7), st.integers(0, 2**31), st.integers(1, 3))
def test_held_karp_is_the_least_order_the_ranks_allow(n: int, seed: int, levels: int) -> None:
    rng = np.random.default_rng(seed)
    cost = rng.uniform(0.5, 6.0, (n, n))  # asymmetric
    start = rng.uniform(0.5, 6.0, n)
    ranks = rng.integers(0, levels, n).tolist()
    got = order_holes(cost, start, ranks)
    assert sorted(got.order) == list(range(n))
    assert all(ranks[a] <= ranks[b] for a, b in itertools.pairwise(got.order))
    assert got.move_s == pytest.approx(_brute_force(cost, start, ranks), rel=1e-12)


def _face(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n holes scattered over a 6 × 5 m face 11 m out, all reachable: their IK move costs."""
    rng = np.random.default_rng(seed)
    collars = np.column_stack(
        [rng.uniform(10.8, 11.2, n), rng.uniform(-2.5, 2.5, n), rng.uniform(0.8, 4.2, n)]
    )
    toes = collars + np.array([4.5, 0.0, 0.2])
    reach = check_holes(RIG, [str(i) for i in range(n)], collars, toes)
    assert all(r.reachable for r in reach)
    q = np.array([r.joints for r in reach])
    return move_time_s(RIG, q[:, None, :], q[None, :, :]), move_time_s(RIG, np.zeros(6), q)


@pytest.mark.parametrize("n, seed", [(12, 1), (14, 2), (15, 3)])
def test_or_tools_is_within_one_percent_of_held_karp(
    n: int, seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The solver used above 15 holes, on faces small enough to prove: within 1 % of optimal."""
    cost, start = _face(n, seed)
    ranks = [0] * n
    bound = held_karp(cost, start, ranks)
    monkeypatch.setattr(sequencing, "EXACT_MAX_HOLES", 0)
    heuristic = order_holes(cost, start, ranks)
    assert heuristic.method == "or-tools" and sorted(heuristic.order) == list(range(n))
    assert bound <= heuristic.move_s <= 1.01 * bound


def test_a_full_face_keeps_its_precedences_and_moves_less_than_in_plan_order() -> None:
    rig_plan = plan_to_rig(
        load_plan(PLANS / "face-demo.json"), registration(str(PLANS / "face-demo-survey.json"), RIG)
    )
    seq = sequence_plan(RIG, rig_plan)
    assert seq.method == "or-tools"
    assert sorted(seq.ids) == sorted(h.id for h in rig_plan.holes)
    types = {h.id: h.type or "undefined" for h in rig_plan.holes}
    ranks = [DEFAULT_RANKS[types[i]] for i in seq.ids]
    assert ranks == sorted(ranks)  # cut and relief first, contour and lifters last
    assert len(set(ranks)) == 3
    assert 0 < seq.move_s < seq.plan_order_move_s
    # a precedence the other way round is kept just as well
    lifters_first = parse_ranks("contour,lifter;stoping,undefined;cut,relief")
    seq2 = sequence_plan(RIG, rig_plan, ranks=lifters_first)
    ranks2 = [lifters_first[types[i]] for i in seq2.ids]
    assert ranks2 == sorted(ranks2)
    plain = sequence_plan(RIG, rig_plan, "plan")
    assert plain.ids == [h.id for h in rig_plan.holes] and plain.method == "plan"
    assert in_order(rig_plan, seq.ids).holes[0].id == seq.ids[0]


def test_bad_precedences_and_orders_are_refused_with_the_reason() -> None:
    with pytest.raises(ValueError, match="unknown hole type 'cutt'"):
        parse_ranks("cutt,relief;stoping,undefined;contour,lifter")
    with pytest.raises(ValueError, match="given twice"):
        parse_ranks("cut,cut;relief,stoping,undefined;contour,lifter")
    with pytest.raises(ValueError, match="missing lifter"):
        parse_ranks("cut,relief;stoping,undefined;contour")
    with pytest.raises(ValueError, match="every hole of the plan once"):
        in_order(load_plan(PLANS / "traelen.json"), ["1", "1", "2", "3", "4", "5", "6"])


def _plan_check(*extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "jumbo", "plan", "check", "plans/flekkefjord.json", *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_plan_check_reports_the_order_and_its_move_time() -> None:
    def check(*extra: str) -> dict[str, object]:
        r = _plan_check("--json", *extra)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)["sequence"]  # type: ignore[no-any-return]

    optimal, plan = check(), check("--sequence", "plan")
    assert optimal["method"] == "held-karp" and plan["method"] == "plan"
    assert plan["order"] == ["1", "2", "3", "4"]
    assert sorted(optimal["order"]) == ["1", "2", "3", "4"]  # type: ignore[type-var]
    assert 0 < optimal["move_s"] <= plan["move_s"] == plan["plan_order_move_s"]  # type: ignore[operator]
    bad = _plan_check("--precedence", "x")
    assert (
        bad.returncode == 2 and "--precedence 'x': precedence: unknown hole type 'x'" in bad.stderr
    )
