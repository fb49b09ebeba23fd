"""The calibration's pose program stops on rock contact and refuses a move that passes too close
to the rock, as the sequencer's MOVE does; otherwise it drives and holds each pose."""

from __future__ import annotations

import numpy as np

from controller.plans import load_plan
from controller.posedrive import PoseProgram
from controller.reach import check_holes
from controller.rig_model import load_rig
from controller.workspace import fit_face
from tests.conftest import PLANS, ready_feedback

RIG = load_rig()
PLAN = load_plan(PLANS / "traelen.json")


def _approach_pose() -> np.ndarray:
    [r] = check_holes(RIG, ["1"], PLAN.collars_m()[:1], PLAN.toes_m()[:1])
    return np.array(r.joints)


def test_a_pose_no_move_reaches_clear_of_the_rock_is_left_out_before_anything_moves() -> None:
    n = fit_face(PLAN.collars_m(), PLAN.toes_m()).normal
    near = fit_face(PLAN.collars_m() - 0.3 * n, PLAN.toes_m() - 0.3 * n)
    p = PoseProgram(RIG, [_approach_pose()], face=near)
    out = p.tick(0.0, ready_feedback(), 0.0)
    assert p.done and not p.fault
    [(index, why)] = p.skipped
    assert index == 0 and why.startswith("no move keeps 0.10 m from the face")
    assert out.valves == [0] * 8 and not out.motion_enable


def test_rock_contact_stops_the_program() -> None:
    p = PoseProgram(RIG, [_approach_pose()], face=fit_face(PLAN.collars_m(), PLAN.toes_m()))
    out = p.tick(0.0, ready_feedback(), 0.0)
    assert not p.fault and out.motion_enable
    out = p.tick(0.01, ready_feedback(contact=True), 0.0)
    assert p.fault.endswith("the feeder front touched the rock") and not out.motion_enable
    assert out.valves == [0] * 8
