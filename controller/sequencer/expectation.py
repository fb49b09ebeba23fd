"""What the valve commands should have done: each axis's expected motion, for the safety monitor.

Axes ``x`` (8): joints 1–6 (rad or m), the feeder telescope θ7 (m), the rock drill r (m). With
``u`` a valve command (±10000), ``d`` the rig file's deadband and ``v_full`` the axis's
full-valve speed, the speed a command asks for is::

    v_cmd(u) = sign(u) · max(0, |u|/10000 − d) / (1 − d) · v_full

Through the valves' first-order lag ``τ = valve_lag_s``, every cycle::

    v̂ ← v̂ + (v_cmd − v̂) · min(1, dt/τ),    ê ← ê + v̂ · dt

ê is where the commands should have taken each axis (and ê_fast, the same through τ/2, for the
stall check: :data:`FAST_LAG_FRACTION`). With the front on the rock the feeder
telescope cannot go forward and the rock drill goes forward only at the slowest penetration;
a second integral (free) leaves out the rock's stop, since a front on a sloping facet may slide.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from controller.pid import VALVE_MAX
from controller.rig_model import RigModel

AXES = 8

FAST_LAG_FRACTION = 0.5
"""A third integral runs the same commands through half the lag (0.1 s for the rig file's 0.2 s:
the fast end of what its assumption says valves do, 0.1-0.3 s). After a command ends, a faster
valve's motion stops sooner: the stall check expects no more than the smaller of the two, so
the tail of a slow model never stands in for motion a fast valve has already made."""


def at_or_before(history: deque[Any], t_s: float) -> Any:
    """The newest ``(t, …)`` entry of a time-ordered history at or before ``t_s``, or ``None``."""
    for item in reversed(history):
        if item[0] <= t_s + 1e-9:
            return item
    return None


class ValveExpectation:
    """The commands sent so far, as speeds (a ring of the last ``valve_response_s``) and as the
    displacements they should have caused (ê, at the rock and free)."""

    def __init__(self, rig: RigModel) -> None:
        self.rig = rig
        self.s = rig.safety
        self.deadband = rig.control.valve_deadband
        self.v_full = np.array(
            [j.valve_velocity_max for j in rig.joints]
            + [rig.feeder_telescope.valve_velocity_max, rig.control.rock_drill_feed_m_s]
        )
        n = max(1, round((self.s.valve_response_s + self.s.link_jitter_s) * rig.control.rate_hz))
        self.ring = np.zeros((n + 1, AXES))
        """The last ``valve_response_s`` of commanded speeds (one row per cycle)."""
        self._ring_k = 0
        self.v_cmd_now = np.zeros(AXES)
        """The speeds the last cycle's commands ask for."""
        self._expect: deque[tuple[float, np.ndarray]] = deque()
        self._v_hat = np.zeros(AXES)
        self._e_hat = np.zeros(AXES)
        self._v_free = np.zeros(AXES)
        self._e_free = np.zeros(AXES)
        self._v_fast = np.zeros(AXES)
        self._e_fast = np.zeros(AXES)
        self._t_cmd: float | None = None

    def forget(self) -> None:
        """Motion starts again: no expected displacement reaches back across the stop (the
        speed the last commands give through the lag still counts)."""
        self._expect.clear()

    def v_cmd(self, valves: Sequence[int]) -> np.ndarray:
        u = np.abs(np.asarray(valves, dtype=np.float64)) / VALVE_MAX
        mag = np.clip((u - self.deadband) / (1.0 - self.deadband), 0.0, 1.0)
        return np.sign(valves) * mag * self.v_full

    def commanded(self, valves: Sequence[int]) -> None:
        """Record the valves sent this cycle (after the sequencer; zeros on a stop)."""
        self.v_cmd_now = self.v_cmd(valves)
        self.ring[self._ring_k % len(self.ring)] = self.v_cmd_now
        self._ring_k += 1

    def recent(self, n: int) -> np.ndarray:
        """The last ``n`` cycles' commanded speeds (at most the ring), newest first."""
        n = min(len(self.ring), n)
        return self.ring[(self._ring_k - 1 - np.arange(n)) % len(self.ring)]

    def advance(self, t_s: float, contact: bool) -> None:
        """One cycle of the lag and the integrals above, to ``t_s``."""
        if self._t_cmd is not None:
            dt = t_s - self._t_cmd
            k = min(1.0, dt / self.s.valve_lag_s)
            k_fast = min(1.0, dt / (FAST_LAG_FRACTION * self.s.valve_lag_s))
            self._v_hat += (self.v_cmd_now - self._v_hat) * k
            self._v_free += (self.v_cmd_now - self._v_free) * k
            self._v_fast += (self.v_cmd_now - self._v_fast) * k_fast
            self._e_free = self._e_free + self._v_free * dt
            if contact:
                for v in (self._v_hat, self._v_fast):
                    v[6] = min(v[6], 0.0)
                    v[7] = min(v[7], self.s.penetration_min_m_s)
            self._e_hat = self._e_hat + self._v_hat * dt
            self._e_fast = self._e_fast + self._v_fast * dt
        self._t_cmd = t_s
        self._expect.append((t_s, np.concatenate([self._e_hat, self._e_free, self._e_fast])))
        keep = (
            self.s.stall_window_long_s
            + self.s.link_jitter_s
            + self.rig.control.feedback_timeout_s
            + self.s.velocity_window_s
        )
        while len(self._expect) > 2 and self._expect[1][0] <= t_s - keep:
            self._expect.popleft()

    def expected(self, t0: float, t1: float) -> np.ndarray | None:
        """Expected displacements over ``[t0, t1]`` (columns: at the rock, free, at the rock
        through the fast lag), with the
        machine's response up to ``link_jitter_s`` earlier or later than its stamp says: one
        row per shift (−J, −J/2, 0, J/2, J)."""
        out = []
        j = self.s.link_jitter_s
        for shift in sorted({-j, -0.5 * j, 0.0, 0.5 * j, j}):
            a = at_or_before(self._expect, t0 - shift)
            b = at_or_before(self._expect, t1 - shift)
            if a is None or b is None:
                return None
            out.append(b[1] - a[1])
        return np.array(out)
