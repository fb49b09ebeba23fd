"""The controller's face model and the workspace check of every move."""

from __future__ import annotations

import numpy as np

from controller.plans import load_plan
from controller.reach import check_holes
from controller.rig_model import load_rig
from controller.sequencer import Sequencer
from controller.sequencer.moves import plan_moves
from controller.trajectory import plan_move
from controller.workspace import feed_points, fit_face, move_clearance
from tests.conftest import PLANS

RIG = load_rig()


def test_face_model_passes_through_every_collar() -> None:
    plan = load_plan(PLANS / "traelen.json")
    face = fit_face(plan.collars_m(), plan.toes_m())
    assert np.allclose(face.clearance_m(plan.collars_m()), 0.0, atol=1e-9)
    ahead = plan.collars_m() + 0.5 * face.normal
    assert np.allclose(face.clearance_m(ahead), -0.5, atol=1e-9)


def test_approach_pose_keeps_the_approach_clearance() -> None:
    plan = load_plan(PLANS / "traelen.json")
    face = fit_face(plan.collars_m(), plan.toes_m())
    for r in check_holes(RIG, [h.id for h in plan.holes], plan.collars_m(), plan.toes_m()):
        front = feed_points(RIG, np.array(r.joints), 0.0)[0]
        assert 0.25 < face.clearance_m(front[None])[0] < 0.35


def test_a_move_into_the_rock_is_caught_and_routed_through_a_pulled_back_boom() -> None:
    plan = load_plan(PLANS / "flekkefjord.json")
    seq = Sequencer(RIG)
    from controller.sequencer import HoleTarget

    seq.start("w", [HoleTarget(h.id, h.collar, h.toe) for h in plan.holes])
    reach = check_holes(RIG, ["1", "4"], plan.collars_m()[[0, 3]], plan.toes_m()[[0, 3]])
    q1, q4 = (np.array(r.joints) for r in reach)
    # The direct sweep from hole 1 to hole 4 bulges towards the face. With the face model 0.15 m
    # nearer the rig it passes inside the margin: the move goes round, the boom telescope
    # pulled back; 0.25 m nearer, the approach poses themselves are too close and it is refused.
    assert seq._face is not None
    n = seq._face.normal
    near = fit_face(plan.collars_m() - 0.15 * n, plan.toes_m() - 0.15 * n)
    clear, _ = move_clearance(RIG, near, plan_move(RIG, q1, q4), 0.0)
    assert clear < RIG.control.workspace_margin_m
    seq._face = near
    moves, why = plan_moves(RIG, seq._face, q1, q4)
    assert moves is not None and len(moves) == 3, why
    assert (
        min(move_clearance(RIG, near, m, 0.0)[0] for m in moves) >= RIG.control.workspace_margin_m
    )
    assert moves[0].q_target[2] < q1[2]  # the first leg pulls the boom telescope back
    seq._face = fit_face(plan.collars_m() - 0.25 * n, plan.toes_m() - 0.25 * n)
    moves, why = plan_moves(RIG, seq._face, q1, q4)
    assert moves is None and why.startswith("no move keeps 0.10 m from the face (closest -0.18")
