"""Pure move planning: a boom move from one joint vector to the next that keeps off the rock.

A direct Ruckig move (time-optimal, jerk-limited) is taken when every feed point (feeder front,
F_fs origin, boom tip) stays ``workspace_margin_m`` clear of the face model over it. Otherwise the
move goes via the boom telescope pulled back: ``q_from → via_a → via_b → q_to``, where both vias
are their end's pose with joint 3 at ``min(q_from[2], q_to[2]) − 0.6 m`` (at least its minimum).
If that does not keep the margin either, there is no move, and the reason says how close it came.
"""

from __future__ import annotations

import numpy as np

from controller.rig_model import RigModel
from controller.trajectory import JointMove, TrajectoryError, plan_move
from controller.workspace import FaceModel, move_clearance

VIA_BACK_OFF_M = 0.6
"""How far the boom telescope pulls back for a move that would pass too close to the face."""


def plan_moves(
    rig: RigModel, face: FaceModel, q_from: np.ndarray, q_to: np.ndarray, step_s: float = 0.05
) -> tuple[list[JointMove] | None, str]:
    """The legs of the move (one, or three via the telescope pulled back), or ``None`` and why;
    the clearance is looked at every ``step_s`` of the move."""
    margin = rig.control.workspace_margin_m
    try:
        direct = plan_move(rig, q_from, q_to)
        clear, _ = move_clearance(rig, face, direct, 0.0, step_s)
        if clear >= margin:
            return [direct], ""
        back = max(rig.joints[2].min, min(q_from[2], q_to[2]) - VIA_BACK_OFF_M)
        via_a = q_from.copy()
        via_a[2] = back
        via_b = q_to.copy()
        via_b[2] = back
        legs = [
            plan_move(rig, q_from, via_a),
            plan_move(rig, via_a, via_b),
            plan_move(rig, via_b, q_to),
        ]
        worst = min(move_clearance(rig, face, m, 0.0, step_s)[0] for m in legs)
        if worst >= margin:
            return legs, ""
        return (
            None,
            f"no move keeps {margin:.2f} m from the face (closest {min(clear, worst):.3f} m)",
        )
    except TrajectoryError as exc:
        return None, f"no trajectory: {exc}"
