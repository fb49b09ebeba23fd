"""The safety monitor: a pure check of the machine against what the controller commands, every
cycle, in every phase, before the sequencer acts. Its stop cannot be overridden: the sequencer
stops on it in the same cycle, and its outputs are zeroed (every valve 0, motion enable off).

Axes ``x`` (8): joints 1–6 (rad or m), the feeder telescope θ7 (m), the rock drill r (m). Each
axis has a full-valve speed ``v_full`` (the rig file's ``valve_velocity_max``; the rock drill's
``rock_drill_feed_m_s``). ``v_cmd(u)`` is the speed a valve command ``u`` asks for, ``v̂`` and
``ê`` that speed through the valves' lag and the displacement it gives
(:mod:`controller.sequencer.expectation`, with the equations).

Checks, in order (each names its threshold in ``[safety]`` of the rig file):

- **e-stop** (machine button): ESTOP in any phase.
- **feedback**: stale frames or a stuck alive counter → FAULT (while active).
- **manual**: the machine in manual → PAUSED. **supervision**: no server heartbeat within
  ``supervision_timeout_s`` → PAUSED.
- **range**: a joint outside its range (+2 cm/rad of slack) → FAULT.
- **jump**: ``|x_k − x_{k−1}| > plausible_rate_factor · v_full · Δt + jump_slack`` → FAULT.
- **envelope**: the feeder front ``p(q) = T(q)·[(slew_to_front + θ7) x̂]`` of the measured joints
  against that of the reference joints (the trajectory in MOVE, the held pose otherwise):
  ``|p(q_meas) − p(q_ref)| > tracking_envelope_m`` (MOVE) or ``hold_envelope_m`` → FAULT.
- **rate** (stuck-open valve, runaway feed): measured ``|v| = |x(t) − x(t − velocity_window_s)| /
  window`` over ``rate_gain_margin · max |v_cmd|`` of the last ``valve_response_s`` plus
  ``rate_margin`` → FAULT.
- **follow** (a valve that does not do what it is told; joints 1–7): ``|v − v̂|`` over the same
  window, with ``v̂`` the commands through a first-order lag ``valve_lag_s``, above
  ``follow_gain · |v̂| + follow_fraction · (max − min of v_cmd over valve_response_s) +
  rate_margin`` → FAULT: the gain is known to ``follow_gain``, and the lag's uncertainty matters
  only in proportion to how much the command changed.
- **stall** (frozen sensor, jammed axis, dead valve): the commands, through a first-order lag
  ``valve_lag_s``, ask for ``Δ̂`` over ``stall_window_s`` (or the longer
  ``stall_window_long_s``, for slow motion; the least of that and the same through half the
  lag, expectation.FAST_LAG_FRACTION); the valve asked for that one
  direction throughout, ``|Δ̂| ≥ stall_expect_min``, and the
  axis moved less than ``stall_fraction · |Δ̂|`` that way, by a margin of one
  ``encoder_count`` (the readings' quantisation) → FAULT. The feeder telescope with its
  front on the rock is exempt; the rock drill in rock is expected to advance only
  ``penetration_min_m_s``.

Time is an argument; nothing here reads a clock or does I/O.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from controller.rig_model import RigModel
from controller.sequencer.expectation import AXES, ValveExpectation, at_or_before
from controller.sequencer.types import Demand, Feedback, StopKind, Trip

RANGE_SLACK = 0.02
"""rad or m beyond a joint's range before a reading is out of range (end stops sit beyond it)."""
END_ZONE_M = 0.02
"""Within 2 cm of an end, going towards it, a feed (telescope, rock drill) may stop on its end
stop, or coast into it after its valve closed: the follow check leaves it alone there."""
AT_REST = 0.005
"""rad/s or m/s: a boom joint slower than this is at rest (the simulator's own threshold for a
boom dragging its bit)."""
REST_SPAN_S = 0.1
"""The span of readings the boom's rest is judged on, the last 0.1 s: over it the encoders'
noise gives 0.9 mrad/s rms (3 mrad/s over the rate check's 30 ms)."""

FOLLOW_AXES = 7
"""The follow check is for the seven cylinders, whose lag the rig file states; the rock drill's
feed motor answers in a few ms, and only the rate and stall checks watch it."""


class SafetyMonitor:
    """The checks above, one :meth:`check` per cycle; :meth:`commanded` records what was sent."""

    def __init__(self, rig: RigModel) -> None:
        self.rig = rig
        self.s = rig.safety
        self.exp = ValveExpectation(rig)
        self.v_full = self.exp.v_full
        self.names = (*rig.joint_names, rig.feeder_telescope.name, "rock_drill")
        self._feed_ranges = (
            (rig.feeder_telescope.min, rig.feeder_telescope.max),
            (0.0, rig.feeder.rock_drill_stroke_m),
        )
        self.lo = np.array([j.min for j in rig.joints]) - RANGE_SLACK
        self.hi = np.array([j.max for j in rig.joints]) + RANGE_SLACK
        self._x: deque[tuple[float, np.ndarray, float]] = deque()
        """Samples: (the machine's own time, readings, that time on this loop's clock)."""
        self._follow_since: dict[int, float] = {}
        """Axis → machine time its follow miss (under twice the tolerance) began."""
        self._contact_t = -math.inf

    def forget(self) -> None:
        """Motion starts again (a start, a resume): the rate and stall windows start afresh,
        so none of them reaches back across the stop. What the valves were last told (and the
        speed it gives through the lag) still bounds what the machine may do for a while."""
        self._x.clear()
        self.exp.forget()
        self._follow_since.clear()

    def boom_speed(self) -> float:
        """The fastest boom joint's mean speed (rad/s or m/s) over the last :data:`REST_SPAN_S`
        of readings; 0 over less than that (fresh after a gap: too little to judge). What a
        start or a resume waits on to be under :data:`AT_REST`, so that the hold it begins
        with is not taken on a boom still coasting from the stop before (its envelope would
        trip on the coast)."""
        if len(self._x) < 2:
            return 0.0
        t, x, _ = self._x[-1]
        old = at_or_before(self._x, t - REST_SPAN_S)
        if old is None:
            return 0.0
        return float(np.abs((x[:6] - old[1][:6]) / (t - old[0])).max())

    def commanded(self, t_s: float, valves: Sequence[int]) -> None:
        """Record the valves sent this cycle (after the sequencer; zeros on a stop)."""
        self.exp.commanded(valves)

    # ----- the check -------------------------------------------------------------------------
    def check(
        self,
        t_s: float,
        fb: Feedback,
        demand: Demand,
        supervision_age_s: float | None,
    ) -> Trip | None:
        """The first check that fails, or ``None``. ``supervision_age_s``: seconds since the
        supervisor's last heartbeat (``None``: never seen)."""
        self.exp.advance(t_s, fb.contact)
        if fb.estop:
            return Trip(StopKind.ESTOP, "estop", "machine e-stop")
        if not fb.fresh:
            self._x.clear()  # stale readings are no basis for a rate or a stall
            self._follow_since.clear()
            if demand.active:
                return Trip(StopKind.FAULT, "feedback", f"lost CAN feedback: {fb.stale_reason}")
            return None
        x = (
            np.array([*fb.q, fb.q7_m, fb.rock_drill_m], dtype=np.float64)
            if fb.sample_x is None
            else fb.sample_x
        )
        # Rates and stalls are judged on samples (when the frames came), not on cycles: a
        # cycle without a new frame repeats the last reading, which is not standing still.
        # Rates over the machine's own clock (its cycle count): exact, however the frames came;
        # the commands they answer are looked up on this loop's clock.
        t_map = t_s if fb.sample_t_s is None else fb.sample_t_s
        t_x = t_map if fb.machine_t_s is None else fb.machine_t_s
        prev = self._x[-1] if self._x else None
        if prev is not None and t_x <= prev[0]:
            prev = self._x[-2] if len(self._x) > 1 else None
        else:
            self._x.append((t_x, x, t_map))
        horizon = max(self.s.velocity_window_s, self.s.stall_window_s, self.s.stall_window_long_s)
        while len(self._x) > 2 and self._x[1][0] <= t_x - horizon - 1e-9:
            self._x.popleft()
        if not demand.active:
            return None
        if not fb.auto_mode:
            return Trip(StopKind.PAUSE, "manual", "machine switched to manual")
        timeout = self.s.supervision_timeout_s
        if supervision_age_s is None or supervision_age_s > timeout:
            return Trip(
                StopKind.PAUSE,
                "supervision",
                f"lost supervision: no heartbeat for {timeout} s",
            )
        t_x, x, t_map = self._x[-1]
        age = t_s - t_map
        if age > self.rig.control.feedback_timeout_s + self.s.link_jitter_s:
            return Trip(
                StopKind.FAULT,
                "feedback",
                f"lost CAN feedback: no whole position sample for {age * 1000:.0f} ms",
            )
        if not np.all(np.isfinite(fb.q)):
            return Trip(StopKind.FAULT, "range", "a joint position reads as not a number")
        if fb.contact:
            self._contact_t = t_s
        # The rock may push the feeder telescope back as the front lands and slides: while the
        # front is on the rock, and a velocity window after, θ7's rate is the rock's doing.
        rock_owns_q7 = t_s - self._contact_t <= self.s.velocity_window_s + 1e-9
        return (
            self._range(x)
            or self._jump(t_x, x, prev, rock_owns_q7)
            or self._envelope(fb, demand)
            or self._rate(t_x, t_map, x, rock_owns_q7)
            or self._stall(t_x, t_map, x)
        )

    def _range(self, x: np.ndarray) -> Trip | None:
        for j, joint in enumerate(self.rig.joints):
            if not (self.lo[j] <= x[j] <= self.hi[j]) or not math.isfinite(x[j]):
                return Trip(
                    StopKind.FAULT,
                    "range",
                    f"{joint.name} at {x[j]:.4f} is outside its range {joint.min}..{joint.max}",
                )
        if not np.all(np.isfinite(x)):
            return Trip(StopKind.FAULT, "range", "a feed position reads as not a number")
        return None

    def _jump(
        self,
        t_s: float,
        x: np.ndarray,
        prev: tuple[float, np.ndarray, float] | None,
        contact: bool,
    ) -> Trip | None:
        if prev is None:
            return None
        dt = t_s - prev[0]
        allowed = self.s.plausible_rate_factor * self.v_full * dt + self.s.jump_slack
        step = np.abs(x - prev[1])
        if contact:
            step[6] = 0.0  # the rock may push the feeder telescope back as the front slides
        bad = np.flatnonzero(step > allowed)
        if bad.size:
            j = int(bad[0])
            return Trip(
                StopKind.FAULT,
                "jump",
                f"{self.names[j]} reading jumped {step[j]:.4f} in {dt * 1000:.0f} ms "
                f"(the hydraulics allow {allowed[j]:.4f}): sensor fault",
            )
        return None

    def _envelope(self, fb: Feedback, demand: Demand) -> Trip | None:
        if demand.q_ref_rad is None:
            return None
        q7 = float(fb.q7_m)
        off = float(
            np.linalg.norm(
                self.rig.feeder_front_m(fb.q, q7) - self.rig.feeder_front_m(demand.q_ref_rad, q7)
            )
        )
        limit = self.s.tracking_envelope_m if demand.moving else self.s.hold_envelope_m
        limit += self.s.link_jitter_s * self.s.jitter_envelope_m_s  # corrections come later
        if not off <= limit:  # NaN included
            where = "its trajectory" if demand.moving else "the held pose"
            return Trip(
                StopKind.FAULT,
                "envelope",
                f"feeder front {off * 100:.1f} cm from {where} (limit {limit * 100:.1f} cm)",
            )
        return None

    def _rate(self, t_s: float, t_map: float, x: np.ndarray, rock_owns_q7: bool) -> Trip | None:
        old = at_or_before(self._x, t_s - self.s.velocity_window_s)
        if old is None or t_s - old[0] <= 0:
            return None
        w = t_s - old[0]
        # what the commands asked for over the machine's own interval w, ending when the new
        # reading came: not from when the old one came, whose delay on the link may differ
        # from the new one's (frames in bursts); the shifts cover the common delay
        both = self.exp.expected(t_map - w, t_map)
        if both is None:
            return None
        v = (x - old[1]) / w
        v_hat = both[len(both) // 2, :AXES] / w  # the unshifted row, in the middle
        free = both[:, AXES : 2 * AXES]
        v_lo = np.minimum(both[:, :AXES].min(axis=0), free.min(axis=0)) / w
        v_hi = np.maximum(both[:, :AXES].max(axis=0), free.max(axis=0)) / w
        hi, lo = self.exp.ring.max(axis=0), self.exp.ring.min(axis=0)
        cmd = np.maximum(hi, -lo)
        change = hi - lo
        over = self.s.rate_gain_margin * cmd + self.s.rate_margin
        off = (
            self.s.follow_gain * np.abs(v_hat)
            + self.s.follow_fraction * change
            + self.s.rate_margin
        )
        if rock_owns_q7:
            v[6] = v_lo[6] = v_hi[6] = 0.0
        over_j = np.flatnonzero(np.abs(v) > over)
        if over_j.size:
            j = int(over_j[0])
            return Trip(
                StopKind.FAULT,
                "rate",
                f"{self.names[j]} moves at {abs(v[j]):.3f}/s while its valve allows "
                f"{over[j]:.3f}/s: stuck valve or runaway",
            )
        miss = np.maximum(v_lo - v, v - v_hi)[:FOLLOW_AXES]
        missing = {
            int(k)
            for k in np.flatnonzero(miss > off[:FOLLOW_AXES])
            if not self._at_end(int(k), x[k], v[k], v_hat[k])
        }
        for j in list(self._follow_since):
            if j not in missing:
                del self._follow_since[j]
        for j in sorted(missing):
            since = self._follow_since.setdefault(j, t_s)
            if miss[j] > 2.0 * off[j] or t_s - since >= self.s.follow_persist_s - 1e-9:
                return Trip(
                    StopKind.FAULT,
                    "follow",
                    f"{self.names[j]} moves at {v[j]:+.3f}/s where its valve commands "
                    f"{v_hat[j]:+.3f}/s (tolerance {off[j]:.3f}/s): it does not follow its valve "
                    "(stuck valve, runaway or frozen sensor)",
                )
        return None

    def _at_end(self, j: int, x_j: float, v_j: float, v_hat_j: float) -> bool:
        """A feed near an end, going towards it (by the reading or the commands)."""
        if j < 6:
            return False
        lo, hi = self._feed_ranges[j - 6]
        toward_lo = min(v_j, v_hat_j) < 0
        toward_hi = max(v_j, v_hat_j) > 0
        return (x_j <= lo + END_ZONE_M and toward_lo) or (x_j >= hi - END_ZONE_M and toward_hi)

    def _stall(self, t_s: float, t_map: float, x: np.ndarray) -> Trip | None:
        for window in (self.s.stall_window_s, self.s.stall_window_long_s):
            trip = self._stall_over(t_s, t_map, x, window)
            if trip is not None:
                return trip
        return None

    def _stall_over(self, t_s: float, t_map: float, x: np.ndarray, window: float) -> Trip | None:
        old = at_or_before(self._x, t_s - window)
        if old is None:
            return None
        w = t_s - old[0]
        both = self.exp.expected(t_map - w, t_map)  # over the machine's interval, as in _rate
        if both is None:
            return None
        # the least motion any of the shifts asks for, through the lag or the fast one, the same
        # way in all of them
        at_rock = np.vstack([both[:, :AXES], both[:, 2 * AXES :]])
        same_way = (np.sign(at_rock) == np.sign(at_rock[0])).all(axis=0)
        expected = np.where(same_way, at_rock[np.abs(at_rock).argmin(axis=0), np.arange(AXES)], 0.0)
        moved = x - old[1]
        rows = self.exp.recent(max(1, round(window * self.rig.control.rate_hz)))
        one_way = (rows * np.sign(expected) >= 0).all(axis=0)  # no reversal in the window
        # The valve asked for one way all along, for enough, and the axis did not go.
        bad = (
            one_way
            & (self.exp.v_cmd_now * expected > 0)
            & (np.abs(expected) >= self.s.stall_expect_min)
            & (
                moved * np.sign(expected) + self.s.encoder_count
                < self.s.stall_fraction * np.abs(expected)
            )
        )
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            return Trip(
                StopKind.FAULT,
                "stall",
                f"{self.names[j]} moved {moved[j] * 1000:+.1f} mm(rad) in {w * 1000:.0f} ms "
                f"while its valve asked for {expected[j] * 1000:+.1f}: frozen sensor, jam or "
                "dead valve",
            )
        return None
