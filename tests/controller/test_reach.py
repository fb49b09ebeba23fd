"""The paper's 11 holes, joint limits, the drill stroke, and the level-feed roll rule."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from controller.holes import feeder_poses, seed_estimates
from controller.kinematics import fk
from controller.plans import load_plan
from controller.reach import check_holes, feed_reserve_m
from controller.rig_model import DEFAULT_RIG_PATH, RigModel, parse_rig
from tests.conftest import PLANS


def _check(rig: RigModel, name: str):
    plan = load_plan(PLANS / name)
    return plan, check_holes(rig, [h.id for h in plan.holes], plan.collars_m(), plan.toes_m())


@pytest.mark.parametrize("name, n", [("flekkefjord.json", 4), ("traelen.json", 7)])
def test_every_paper_hole_is_reachable(rig: RigModel, name: str, n: int) -> None:
    plan, results = _check(rig, name)
    assert len(results) == n
    for h, r in zip(plan.holes, results, strict=True):
        assert r.reachable, r
        assert r.standoff_m == pytest.approx(rig.standoff_m)
        assert r.feeder_telescope_m == pytest.approx(rig.feeder.approach_clearance_m)
        # fk of the joints puts the feed axis through the collar and the toe.
        T = fk(rig.screws_s, rig.M, np.array(r.joints))
        collar = T[:3, 3] + r.standoff_m * T[:3, 0]
        assert np.linalg.norm(collar - np.array(h.collar)) < 1e-4
        toe = collar + r.length_m * T[:3, 0]
        assert np.linalg.norm(toe - np.array(h.toe)) < 1e-4


def test_paper_holes_need_the_telescope_range_facts_states(rig: RigModel) -> None:
    """controller/rigs/README.md: at a 4.25 m standoff the 11 holes need θ3 between 0.70 and 1.85 m."""
    t3 = [
        r.joints[2] for name in ("flekkefjord.json", "traelen.json") for r in _check(rig, name)[1]
    ]
    assert min(t3) == pytest.approx(0.70, abs=0.005)
    assert max(t3) == pytest.approx(1.85, abs=0.005)


def test_flekkefjord_parallel_holes_follow_the_parallel_rule(rig: RigModel) -> None:
    """Holes parallel to x: θ5 = −θ2 and θ6 = −θ1 with θ4 = 0 (controller/rigs/README.md)."""
    for r in _check(rig, "flekkefjord.json")[1]:
        q = r.joints
        assert abs(q[3]) < 1e-5
        assert q[4] == pytest.approx(-q[1], abs=1e-5)
        assert q[5] == pytest.approx(-q[0], abs=1e-5)


def test_level_feed_roll_rule(rig: RigModel) -> None:
    """The target's y axis is horizontal and θ4 stays small on the paper's holes."""
    _, results = _check(rig, "traelen.json")
    for r in results:
        T = fk(rig.screws_s, rig.M, np.array(r.joints))
        assert abs(T[2, 1]) < 1e-4
        assert abs(r.joints[3]) < 0.02


def test_vertical_hole_falls_back_to_rig_y() -> None:
    T = feeder_poses(np.array([[8.0, 0, 1]]), np.array([[8.0, 0, 5]]), np.array([4.0]))[0]
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3))
    assert np.allclose(T[:3, 1], [0, 1, 0])
    assert np.allclose(T[:3, 3], [8.0, 0, -3.0])


def test_far_hole_names_the_boom_telescope(rig: RigModel) -> None:
    collar = np.array([[16.0, 0.5, 2.2]])
    [r] = check_holes(rig, ["far"], collar, collar + [4.0, 0, 0])
    assert not r.reachable
    assert "boom_telescope" in r.reason and "above its limit 2.500 m" in r.reason


def test_hole_too_close_names_the_boom_telescope(rig: RigModel) -> None:
    collar = np.array([[9.0, 0.5, 2.2]])
    [r] = check_holes(rig, ["near"], collar, collar + [4.0, 0, 0])
    assert not r.reachable
    assert "boom_telescope" in r.reason and "below its limit 0.000 m" in r.reason


def test_wide_hole_names_the_slew(rig: RigModel) -> None:
    collar = np.array([[9.0, 9.0, 2.2]])
    [r] = check_holes(rig, ["wide"], collar, collar + [4.0, 0, 0])
    assert not r.reachable
    assert "limit" in r.reason


def test_slightly_far_hole_is_drilled_with_more_feed_extension(rig: RigModel) -> None:
    """Beyond the boom's reach at the nominal standoff, but within the feeder telescope's."""
    collar = np.array([[13.0, 0.6, 2.2]])
    [r] = check_holes(rig, ["stretch"], collar, collar + [4.0, 0, 0])
    assert r.reachable, r
    assert r.standoff_m > rig.standoff_m
    assert rig.feeder.approach_clearance_m < r.feeder_telescope_m <= rig.feeder_telescope.max


def test_hole_longer_than_the_stroke(rig: RigModel) -> None:
    collar = np.array([[11.0, 0.5, 2.2]])
    [r] = check_holes(rig, ["deep"], collar, collar + [6.0, 0, 0])
    assert not r.reachable
    assert r.reason == "hole is 6.00 m long; the rock-drill stroke is 5.40 m"


def test_m_moved_onto_axis_6_still_reaches_every_paper_hole() -> None:
    """controller/rigs/README.md: the paper's M is 3.2 mm off axis 6; the on-axis M must give the same verdicts."""
    text = DEFAULT_RIG_PATH.read_text().replace(
        "position_m = [5.63, 0.82, 2.28]", "position_m = [5.629, 0.823, 2.28]"
    )
    moved = parse_rig(text)
    assert np.allclose(moved.M[:3, 3], [5.629, 0.823, 2.28])
    for name in ("flekkefjord.json", "traelen.json"):
        _, results = _check(moved, name)
        assert all(r.reachable for r in results)


def test_seed_is_exact_for_holes_parallel_to_x(rig: RigModel) -> None:
    q = np.array([0.2, 0.15, 1.1, 0.0, -0.15, -0.2])
    T = fk(rig.screws_s, rig.M, q)
    assert np.allclose(seed_estimates(rig, T)[0], q, atol=0.05)


def test_check_results_are_json_serialisable(rig: RigModel) -> None:
    _, results = _check(rig, "traelen.json")
    json.dumps([dataclasses.asdict(r) for r in results])


NEAR_X_M = 10.0
"""A collar the boom reaches at the nominal standoff with 9 cm of its telescope out, so not
from 0.30 m farther back."""


def test_the_feed_reserve_stands_the_boom_back_and_else_the_nominal_standoff_holds(
    rig: RigModel,
) -> None:
    """Overlapped, every paper hole is drilled from the reserve farther back, the telescope out
    by as much more at contact; a hole the boom reaches only at the nominal standoff is drilled
    from there, and one it cannot reach at all gets the nominal standoff's reason."""
    reserve = feed_reserve_m(rig)
    assert reserve == 0.30 and feed_reserve_m(rig, paper_faithful=True) == 0.0
    plan, nominal = _check(rig, "traelen.json")
    back = check_holes(
        rig, [h.id for h in plan.holes], plan.collars_m(), plan.toes_m(), reserve_m=reserve
    )
    for n, r in zip(nominal, back, strict=True):
        assert r.reachable, r
        assert r.standoff_m == pytest.approx(rig.standoff_m + reserve)
        assert r.feeder_telescope_m == pytest.approx(n.feeder_telescope_m + reserve)
    near = np.array([[NEAR_X_M, 0.5, 2.2]])
    [n] = check_holes(rig, ["near"], near, near + [4.0, 0, 0])
    [r] = check_holes(rig, ["near"], near, near + [4.0, 0, 0], reserve_m=reserve)
    assert n.reachable and r.reachable
    assert r.standoff_m == n.standoff_m == pytest.approx(rig.standoff_m)
    assert r.joints == pytest.approx(n.joints)
    too_near = np.array([[9.0, 0.5, 2.2]])
    [n] = check_holes(rig, ["nearer"], too_near, too_near + [4.0, 0, 0])
    [r] = check_holes(rig, ["nearer"], too_near, too_near + [4.0, 0, 0], reserve_m=reserve)
    assert not r.reachable and r.reason == n.reason and "below its limit" in r.reason
