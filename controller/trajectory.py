"""Time-optimal, jerk-limited, time-synchronised joint moves (Ruckig), checked before use.

A move goes from the current joints (at rest, or with a current velocity) to the target joints
of the six IK joints; all joints start and finish together. Every sample is checked against the
position range and the velocity limit of each joint: a sample outside them raises
:class:`TrajectoryError` instead of reaching a valve.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory

from controller.errors import TrajectoryError
from controller.rig_model import RigModel

_SLACK = 1e-6
START_SLACK = 0.01
"""rad or m: a boom at rest on an end stop, or an encoder whose zero is a few mrad off (an
uncalibrated machine), may read this far outside the range; the move then starts from the
nearest point of the range and the PID takes up the difference (at most 10 cm at 10 m, inside
the tracking envelope's start)."""


@dataclass(frozen=True)
class JointMove:
    trajectory: Trajectory
    duration_s: float
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    q_target: np.ndarray

    def __deepcopy__(self, memo: dict[int, object]) -> JointMove:
        return self  # immutable once planned: a copy of a controller shares its moves

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(θ_d, θ̇_d)`` at time ``t_s`` since the start (held at the end after ``duration_s``)."""
        q, v = self.samples(np.array([t_s]))
        return q[0], v[0]

    def samples(self, ts_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(θ_d, θ̇_d)`` at each time of ``ts_s`` (rows), each checked as :meth:`sample`."""
        t = np.clip(np.asarray(ts_s, dtype=np.float64), 0.0, self.duration_s)
        at = [self.trajectory.at_time(float(x)) for x in t]
        n = len(self.q_target)
        q = np.array([a[0] for a in at], dtype=np.float64).reshape(len(t), n)
        v = np.array([a[1] for a in at], dtype=np.float64).reshape(len(t), n)
        finite = np.isfinite(q).all(axis=1) & np.isfinite(v).all(axis=1)
        with np.errstate(invalid="ignore"):  # NaN compares false: those rows are caught above
            bad = (
                (q < self.q_min - _SLACK)
                | (q > self.q_max + _SLACK)
                | (np.abs(v) > self.v_max * (1 + 1e-6) + _SLACK)
            )
        wrong = ~finite | bad.any(axis=1)
        if wrong.any():  # the first wrong sample, as one at a time would find it
            k = int(np.flatnonzero(wrong)[0])
            if not bool(np.asarray(finite)[k]):
                raise TrajectoryError(f"non-finite trajectory sample at t = {t[k]:.3f} s")
            i = int(np.flatnonzero(bad[k])[0])
            raise TrajectoryError(
                f"trajectory sample at t = {t[k]:.3f} s breaks joint {i + 1}'s limits "
                f"(q {q[k, i]:.4f}, v {v[k, i]:.4f})"
            )
        return q, v


def plan_move(
    rig: RigModel, q_from: np.ndarray, q_to: np.ndarray, v_from: np.ndarray | None = None
) -> JointMove:
    """Ruckig offline ``calculate`` of a synchronised move; limits from the rig file."""
    n = len(rig.joints)
    q_from = np.asarray(q_from, dtype=np.float64)
    q_to = np.asarray(q_to, dtype=np.float64)
    for name, q, slack in (("start", q_from, START_SLACK), ("target", q_to, 1e-3)):
        if not np.all(np.isfinite(q)):
            raise TrajectoryError(f"{name} joints are not finite")
        bad = np.flatnonzero((q < rig.q_min - slack) | (q > rig.q_max + slack))
        if bad.size:
            j = rig.joints[int(bad[0])]
            raise TrajectoryError(
                f"{name} joint {j.name} {q[bad[0]]:.4f} is outside {j.min}..{j.max}"
            )
    inp = InputParameter(n)
    inp.current_position = np.clip(q_from, rig.q_min, rig.q_max).tolist()
    inp.current_velocity = (
        [0.0] * n if v_from is None else np.asarray(v_from, dtype=np.float64).tolist()
    )
    inp.current_acceleration = [0.0] * n
    inp.target_position = np.clip(q_to, rig.q_min, rig.q_max).tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    v_max = np.array([j.velocity_max for j in rig.joints])
    inp.max_velocity = v_max.tolist()
    inp.max_acceleration = [j.acceleration_max for j in rig.joints]
    inp.max_jerk = [j.jerk_max for j in rig.joints]
    otg = Ruckig(n)
    traj = Trajectory(n)
    result = otg.calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise TrajectoryError(f"Ruckig could not plan the move: {result}")
    return JointMove(
        traj, float(traj.duration), rig.q_min, rig.q_max, v_max, np.asarray(inp.target_position)
    )
