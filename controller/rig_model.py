"""The rig model: the boom's geometry, limits and feeder, loaded once from a TOML rig file.

The file is data (``controller/rigs/zeta_x.toml`` for the paper's AMV ZETA X). It is validated
once, at the edge, into frozen pydantic models; everything downstream takes the model as an
argument. Numbers the paper gives carry their equation number in the file; every other number must
carry a reason under the table's ``assumptions``, or the file is refused.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from controller.errors import RigFileError
from controller.kinematics.chain import fk
from controller.kinematics.ik import IKSettings, StopRule

DEFAULT_RIG_PATH = Path(__file__).with_name("rigs") / "zeta_x.toml"


def front_of(T: np.ndarray, slew_to_front_m: float, q7_m: float | np.ndarray) -> np.ndarray:
    """The feeder front (centraliser) of the feed's pose ``T`` (4×4, or a stack of them, each
    with its telescope extension ``q7_m``): ``p + (slew_to_front_m + θ7) x̂``."""
    reach = slew_to_front_m + np.asarray(q7_m, dtype=np.float64)
    return T[..., :3, 3] + reach[..., None] * T[..., :3, 0]


_LIMIT_FIELDS = (
    "min",
    "max",
    "velocity_max",
    "acceleration_max",
    "jerk_max",
    "valve_velocity_max",
    "pid",
)
_AXIS_TOL = 1e-6


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class _Assumed(_Frozen):
    """A table whose numbers are assumptions: each named field needs a reason."""

    assumptions: dict[str, str] = Field(default_factory=dict)
    assumed_fields: ClassVar[tuple[str, ...]] = ()

    @model_validator(mode="after")
    def _every_assumption_has_a_reason(self) -> _Assumed:
        for key in self.assumptions:
            if key not in type(self).model_fields or key == "assumptions":
                raise ValueError(f"assumptions.{key}: no such field to explain")
        for name in self.assumed_fields:
            if getattr(self, name, None) is None:
                continue  # an optional number left out: nothing to explain
            reason = self.assumptions.get(name, "").strip()
            if not reason:
                raise ValueError(
                    f"{name}: the paper does not give this number; add assumptions.{name} "
                    "with the reasoning behind it"
                )
        return self


class PIDGains(_Frozen):
    """Gains of paper eq. 17 in valve units (±10000 = ±100 %): per rad (or m), rad·s, rad/s."""

    kp: float = Field(ge=0)
    ki: float = Field(ge=0)
    kd: float = Field(ge=0)
    kff: float = Field(ge=0)


class JointLimits(_Assumed):
    """Position range, trajectory limits (rad or m, per s, s², s³), valve and PID of one joint."""

    min: float
    max: float
    velocity_max: float = Field(gt=0)
    acceleration_max: float = Field(gt=0)
    jerk_max: float = Field(gt=0)
    valve_velocity_max: float = Field(gt=0)
    """Joint velocity at a fully open valve (10000)."""
    pid: PIDGains
    assumed_fields = _LIMIT_FIELDS

    @model_validator(mode="after")
    def _range(self) -> JointLimits:
        if not (math.isfinite(self.min) and math.isfinite(self.max)):
            raise ValueError("min and max must be finite numbers")
        if not self.min < self.max:
            raise ValueError(f"max must be greater than min (got min {self.min}, max {self.max})")
        return self


class ChainJoint(JointLimits):
    """One joint of the IK chain: a screw axis in F_s at home (paper eq. 1)."""

    name: str = Field(min_length=1)
    type: Literal["revolute", "prismatic"]
    screw: tuple[float, float, float, float, float, float]
    origin_m: tuple[float, float, float]

    @model_validator(mode="after")
    def _screw_is_a_joint_axis(self) -> ChainJoint:
        w = np.array(self.screw[:3])
        v = np.array(self.screw[3:])
        if self.type == "revolute":
            if abs(np.linalg.norm(w) - 1.0) > _AXIS_TOL:
                raise ValueError(
                    f"screw: a revolute axis needs |ω| = 1 (got {np.linalg.norm(w):.6g})"
                )
            if abs(float(w @ v)) > _AXIS_TOL:
                raise ValueError("screw: a revolute joint has zero pitch, so ω · v must be 0")
            # v = −ω × q for a point q on the axis (Modern Robotics eq. 3.70).
            miss = np.linalg.norm(v + np.cross(w, np.array(self.origin_m)))
            if miss > _AXIS_TOL:
                raise ValueError(f"origin_m: not on the joint axis (off by {miss:.3g} m)")
        else:
            if np.linalg.norm(w) > _AXIS_TOL or abs(np.linalg.norm(v) - 1.0) > _AXIS_TOL:
                raise ValueError("screw: a prismatic axis needs ω = 0 and |v| = 1")
        return self


class FeederTelescope(JointLimits):
    """Joint 7 (paper Table 1): slides the feed along the x axis of F_fs; not in the IK chain."""

    name: str = "feeder_telescope"


class Feeder(_Assumed):
    """Feeder geometry along its axis, the x axis of F_fs (m)."""

    slew_to_front_m: float = Field(gt=0)
    """From the origin of F_fs to the feeder front (centraliser) at zero telescope."""
    approach_clearance_m: float = Field(gt=0)
    """Gap between the feeder front and the collar while the boom moves to a hole."""
    rock_drill_stroke_m: float = Field(gt=0)
    """Longest hole the rock drill can drill in one pass along the feed."""
    assumed_fields = ("slew_to_front_m", "approach_clearance_m", "rock_drill_stroke_m")


class ControlConfig(_Assumed):
    """The controller's cycle, safety limits and Algorithm 1's feeder and drilling parameters."""

    @model_validator(mode="before")
    @classmethod
    def _renamed(cls, data: object) -> object:
        if isinstance(data, dict) and "joint_tolerance" in data:
            raise ValueError(
                "joint_tolerance: renamed; give revolute_tolerance_rad (rad, revolute joints) "
                "and prismatic_tolerance_m (m, prismatic joints)"
            )
        return data

    rate_hz: float = Field(gt=0, le=1000)
    feedback_period_s: float = Field(gt=0)
    feedback_timeout_s: float = Field(gt=0)
    revolute_tolerance_rad: float = Field(gt=0)
    prismatic_tolerance_m: float = Field(gt=0)
    """A move ends when every joint is this close to its target (Algorithm 1's θ_tol)."""
    settle_timeout_s: float = Field(gt=0)
    valve_deadband: float = Field(ge=0, lt=0.5)
    approach_fast_m_s: float = Field(gt=0)
    approach_scanned_m_s: float | None = Field(default=None, gt=0)
    """The feeder telescope's speed on to its slow zone where a trusted face scan says where the
    rock is (``None``: :attr:`approach_fast_m_s`): at most the telescope's ``velocity_max``."""
    approach_slow_m_s: float = Field(gt=0)
    approach_slow_zone_m: float = Field(ge=0)
    approach_slow_zone_scanned_m: float = Field(ge=0)
    """The creep zone before the rock where a face scan says where it is (else the one above,
    before the planned collar)."""
    contact_creep_m_s: float = Field(gt=0)
    contact_creep_zone_m: float = Field(ge=0)
    contact_creep_slope_deg: float = Field(ge=0, le=90)
    """Where the scan shows a facet at least this steep: the last ``contact_creep_zone_m``
    before the scanned rock at ``contact_creep_m_s``."""
    contact_pressure_bar: float = Field(gt=0)
    collar_depth_m: float = Field(ge=0)
    collar_feed: float = Field(gt=0, le=1)
    telescope_hold: float = Field(ge=0, le=1)
    rock_drill_feed_m_s: float = Field(gt=0)
    retract_setpoint_m: float = Field(gt=0)
    workspace_margin_m: float = Field(ge=0)
    bit_clear_m: float = Field(gt=0)
    """Overlapped phases: the next move may start once the bit's tip is this far out of the
    hole (and the move keeps the margin with the feed as far out as it then is)."""
    approach_funnel_m: float = Field(gt=0)
    """Overlapped phases: the feeder telescope runs out towards the rock once the feeder front
    is this close to where the hole's joints put it; the creep waits for the joints to settle."""
    feed_reserve_m: float | None = Field(default=None, ge=0)
    """Overlapped phases: the boom stands this much farther back from the collar than the
    nominal standoff (``None``: 0), so the feeder telescope has this much more to come back
    with the rock drill and the bit is out of the hole ``feed_reserve_m / rock_drill_feed_m_s``
    sooner; the telescope runs out by it again during the next move, the front then as far
    from the rock as at the nominal standoff (:func:`~controller.reach.feed_reserve_m`)."""
    expected_penetration_m_s: float = Field(gt=0)
    """The rock's penetration rate the round time is predicted with (until holes are drilled)."""
    slide_travel_m: float = Field(default=0.002, gt=0)
    """A front whose telescope travels on more than this from its first touch of the rock to
    the feed pressure built has slid (``controller/slide.py``)."""
    seat_give_m: float = Field(default=0.001, ge=0)
    """The front's seat gives this much on rock it bit before the feed pressure builds: the
    part of the travel on that is no slide. At most :attr:`slide_travel_m`."""
    slide_limit_m: float = Field(default=0.02, gt=0)
    """A slide estimated beyond this (or beyond half the hole's tolerance) is collared again."""
    recollar_tries: int = Field(default=2, ge=0, le=5)
    """How many times a hole is collared again after a slide beyond its limit. Then a slide
    beyond it even at its least skips the hole with the reason; any other is drilled from that
    last, slowest touch (``controller/slide.py``)."""
    recollar_backoff_m: float = Field(default=0.03, gt=0)
    """How far the feeder telescope backs off the rock before it collars again."""

    @model_validator(mode="after")
    def _speeds_slow_down_towards_the_rock(self) -> ControlConfig:
        """Each zone nearer the rock is slower and inside the one before, or the feed would not
        slow down as it nears the face (or would skip a zone silently)."""
        if not self.contact_creep_m_s <= self.approach_slow_m_s <= self.approach_fast_m_s:
            raise ValueError(
                "contact_creep_m_s <= approach_slow_m_s <= approach_fast_m_s expected, got "
                f"{self.contact_creep_m_s}, {self.approach_slow_m_s}, {self.approach_fast_m_s}"
            )
        scanned = self.approach_scanned_m_s
        if scanned is not None and scanned < self.approach_fast_m_s:
            raise ValueError(
                "approach_fast_m_s <= approach_scanned_m_s expected (a scan makes the approach "
                f"no slower), got {self.approach_fast_m_s} and {scanned}"
            )
        if not self.contact_creep_zone_m <= self.approach_slow_zone_scanned_m:
            raise ValueError(
                "contact_creep_zone_m <= approach_slow_zone_scanned_m expected, got "
                f"{self.contact_creep_zone_m} and {self.approach_slow_zone_scanned_m}"
            )
        return self

    @model_validator(mode="after")
    def _the_give_is_part_of_the_travel_allowed(self) -> ControlConfig:
        if not self.seat_give_m <= self.slide_travel_m:
            raise ValueError(
                "seat_give_m <= slide_travel_m expected (the give is part of the travel "
                f"allowed), got {self.seat_give_m} and {self.slide_travel_m}"
            )
        return self

    assumed_fields = (
        "rate_hz",
        "feedback_period_s",
        "feedback_timeout_s",
        "revolute_tolerance_rad",
        "prismatic_tolerance_m",
        "settle_timeout_s",
        "valve_deadband",
        "approach_fast_m_s",
        "approach_scanned_m_s",
        "approach_slow_m_s",
        "approach_slow_zone_m",
        "approach_slow_zone_scanned_m",
        "contact_creep_m_s",
        "contact_creep_zone_m",
        "contact_creep_slope_deg",
        "contact_pressure_bar",
        "collar_depth_m",
        "collar_feed",
        "telescope_hold",
        "rock_drill_feed_m_s",
        "retract_setpoint_m",
        "workspace_margin_m",
        "bit_clear_m",
        "approach_funnel_m",
        "feed_reserve_m",
        "expected_penetration_m_s",
    )


class SafetyConfig(_Assumed):
    """Thresholds of the safety monitor (:mod:`controller.sequencer.safety`); units per field."""

    tracking_envelope_m: float = Field(gt=0)
    """MOVE: feeder front (measured joints) to feeder front (planned joints), m."""
    hold_envelope_m: float = Field(gt=0)
    """Every other phase: feeder front to where the held joints put it, m."""
    plausible_rate_factor: float = Field(gt=1)
    """No axis moves faster than this × its full-valve speed."""
    jump_slack: float = Field(gt=0)
    """rad or m beyond the plausible rate between two samples."""
    velocity_window_s: float = Field(gt=0)
    valve_response_s: float = Field(gt=0)
    rate_gain_margin: float = Field(ge=1)
    rate_margin: float = Field(gt=0)
    """rad/s or m/s added to the speed the commands allow."""
    valve_lag_s: float = Field(gt=0)
    follow_gain: float = Field(gt=0, lt=1)
    follow_fraction: float = Field(gt=0, lt=1)
    follow_persist_s: float = Field(ge=0)
    """A miss under twice the follow tolerance must last this long to be a fault."""
    stall_window_s: float = Field(gt=0)
    stall_window_long_s: float = Field(gt=0)
    stall_expect_min: float = Field(gt=0)
    """rad or m the commands must ask for over the window before standing still is a fault."""
    stall_fraction: float = Field(gt=0, lt=1)
    encoder_count: float = Field(gt=0)
    """One count of a position reading (rad or m): the stall check gives a motion one count."""
    penetration_min_m_s: float = Field(gt=0)
    supervision_timeout_s: float = Field(gt=0)
    link_jitter_s: float = Field(ge=0)
    """How late a feedback frame may show the effect of a command (rates and stalls)."""
    jitter_envelope_m_s: float = Field(ge=0)
    """m of envelope per s of link jitter (the hold corrects that much later)."""
    assumed_fields = (
        "tracking_envelope_m",
        "hold_envelope_m",
        "plausible_rate_factor",
        "jump_slack",
        "velocity_window_s",
        "valve_response_s",
        "rate_gain_margin",
        "rate_margin",
        "valve_lag_s",
        "follow_gain",
        "follow_fraction",
        "follow_persist_s",
        "stall_window_s",
        "stall_window_long_s",
        "stall_expect_min",
        "stall_fraction",
        "encoder_count",
        "penetration_min_m_s",
        "supervision_timeout_s",
        "link_jitter_s",
        "jitter_envelope_m_s",
    )


class IKConfig(_Assumed):
    """Parameters of the Newton–Raphson solver (see :mod:`controller.kinematics.ik`)."""

    damping: float = Field(gt=0)
    max_iterations: int = Field(ge=1, le=10_000)
    collar_tol_m: float = Field(gt=0)
    axis_tol_rad: float = Field(gt=0)
    roll_tol_rad: float = Field(gt=0)
    eps_omega: float = Field(gt=0)
    eps_v: float = Field(gt=0)
    assumed_fields = (
        "damping",
        "max_iterations",
        "collar_tol_m",
        "axis_tol_rad",
        "roll_tol_rad",
    )


FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class CalibrationTable(_Frozen):
    """``[calibration]``: what ``jumbo calibrate`` identified (:mod:`controller.calibration`).

    The joints' screws and origins in the file are then the calibrated ones; these are the
    encoder model and the droop, ``θ = (reading − zero) / scale``,
    ``θ_2' = θ_2 + (c_1 L + c_2 L²) cos θ_2 + c_3 cos(θ_2 + θ_5)`` and
    ``θ_5' = θ_5 + c_4 cos(θ_2 + θ_5)`` (L the boom length, m)."""

    zero: tuple[FiniteFloat, ...]
    """Per joint of the chain: reading − true value at zero, rad or m."""
    scale: tuple[float, ...]
    """Per joint: reading per unit of true motion (1 but for a measured prismatic joint)."""
    droop: tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat]
    """``(c_1, c_2, c_3, c_4)``: rad/m, rad/m², rad, rad."""
    feed_tilt: tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat] = (0.0, 0.0, 0.0, 0.0)
    """``(a_p, b_p, a_y, b_y)``: rad/m, rad, rad/m, rad: how the feed axis turns under the
    drilling feed force (:meth:`RigModel.feed_tilt_rad`); all 0 when it was not measured."""
    poses: int = Field(ge=1)
    residual_rms_m: float = Field(ge=0)
    sigma: dict[str, float] = Field(default_factory=dict)
    """One standard deviation of every identified parameter, by name."""
    source: str = ""


class RigTarget(_Assumed):
    """A survey target fixed on the rig, at ``position_m`` in F_s."""

    name: str = Field(min_length=1)
    position_m: tuple[float, float, float]
    assumed_fields = ("position_m",)


class Home(_Frozen):
    """M of eq. 1 (``T_rig_fs`` at home)."""

    position_m: tuple[float, float, float]
    rotation: tuple[
        tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]
    ]

    @model_validator(mode="after")
    def _rotation(self) -> Home:
        R = np.array(self.rotation)
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
            raise ValueError("rotation: must be a rotation matrix (orthonormal, det +1)")
        return self


SCAN_NEAR_M = 0.004
"""How much nearer than the face scan says the rock can stand on a hole's axis
(``tests/controller/test_facescan.py``: never more than 4 mm on any plane)."""


SCAN_STEP_DOWN_LAGS = 3.0
"""The scan's speed steps down to the fast speed this many valve lags (at the fast speed) before
the scanned slow zone (``controller/sequencer/phases.py``)."""


def scan_speed_at_zone_m_s(v_scan_m_s: float, v_fast_m_s: float) -> float:
    """What is left of the scan's speed at the slow zone's edge: stepped down to ``v_fast``
    ``L = SCAN_STEP_DOWN_LAGS · τ · v_fast`` before it, through a first-order lag τ it has run
    ``x(u) = v_fast τ u + (v_scan − v_fast) τ (1 − e^(−u))`` after ``u = t/τ``; ``x = L`` solved
    for ``u`` (Newton), the speed is then ``v_fast + (v_scan − v_fast) e^(−u)`` (τ drops out:
    7 % of the step for 0.20 → 0.15 m/s)."""
    step = v_scan_m_s - v_fast_m_s
    if step <= 0:
        return v_fast_m_s
    u = SCAN_STEP_DOWN_LAGS
    for _ in range(30):
        f = v_fast_m_s * u + step * (1.0 - math.exp(-u)) - SCAN_STEP_DOWN_LAGS * v_fast_m_s
        u -= f / (v_fast_m_s + step * math.exp(-u))
    return v_fast_m_s + step * math.exp(-u)


class RigModel(_Frozen):
    """The whole rig, validated and immutable; arrays are read-only views for the kinematics."""

    schema_version: Literal[1]
    name: str = Field(min_length=1)
    source: str = ""
    home: Home
    joints: tuple[ChainJoint, ...] = Field(min_length=1)
    feeder_telescope: FeederTelescope
    feeder: Feeder
    ik: IKConfig
    control: ControlConfig
    safety: SafetyConfig
    targets: tuple[RigTarget, ...] = ()
    calibration: CalibrationTable | None = None

    @model_validator(mode="after")
    def _consistent(self) -> RigModel:
        cal = self.calibration
        if cal is not None and not (len(cal.zero) == len(cal.scale) == len(self.joints)):
            raise ValueError("calibration: zero and scale need one number per joint")
        if cal is not None and not all(0.9 < v < 1.1 for v in cal.scale):
            raise ValueError("calibration.scale: each within 10 % of 1")
        names = [j.name for j in self.joints] + [self.feeder_telescope.name]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"joints: names must be unique (repeated: {', '.join(dup)})")
        targets = [t.name for t in self.targets]
        if len(set(targets)) != len(targets):
            raise ValueError("targets: names must be unique")
        scanned = self.control.approach_scanned_m_s
        if scanned is not None and scanned > self.feeder_telescope.velocity_max:
            raise ValueError(
                f"control.approach_scanned_m_s: {scanned} m/s is faster than the feeder "
                f"telescope's velocity_max ({self.feeder_telescope.velocity_max} m/s)"
            )
        self._zones_hold_the_coast()
        if self.feeder.approach_clearance_m > self.feeder_telescope.max:
            raise ValueError(
                "feeder.approach_clearance_m: larger than feeder_telescope.max, so the feed could "
                "never reach the face"
            )
        reserve = self.control.feed_reserve_m or 0.0
        if self.feeder.approach_clearance_m + reserve > self.feeder_telescope.max / 2:
            raise ValueError(
                f"control.feed_reserve_m: {reserve} m with the approach clearance "
                f"({self.feeder.approach_clearance_m} m) takes more than half the feeder "
                f"telescope's {self.feeder_telescope.max} m, which is left for the rock nearer "
                "or farther than planned"
            )
        return self

    def _zones_hold_the_coast(self) -> None:
        """Each slow zone of the approach holds the feed's coast through the valves' lag. Slowed
        from ``v_in`` to ``v_zone`` at the zone's edge, a feed that follows its valve through a
        first-order lag τ (``safety.valve_lag_s``) runs ``Δ τ`` (``Δ = v_in − v_zone``) farther
        than one that slowed at once. A scanned zone also holds the scan's error (the rock up to
        :data:`SCAN_NEAR_M` nearer than it says):

            zone ≥ Δ τ (+ SCAN_NEAR_M with the scan).

        ``v_in`` is the fast speed, or with the scan's speed what is left of it at the zone's
        edge after its step down (:func:`scan_speed_at_zone_m_s`). At that limit the rock is
        met, ``s = t/τ`` after the edge, where ``v_zone s = Δ e^(−s)``, at ``v_zone (1 + s)``: a
        multiple of the zone's speed that depends on ``Δ / v_zone`` only, not on τ (2.2× for
        0.15 → 0.03 m/s). So a rig whose valve lag is measured slower at commissioning keeps,
        with zones this long, the worst touch the zones were sized for in the simulator, not a
        harder one. (The creep zone inside the scanned one is entered at what speed is left of
        that slowing, not at ``v_zone``: not checked so.)"""
        c, lag = self.control, self.safety.valve_lag_s
        scanned_in = c.approach_fast_m_s
        if c.approach_scanned_m_s is not None:
            scanned_in = scan_speed_at_zone_m_s(c.approach_scanned_m_s, c.approach_fast_m_s)
        for name, zone, margin_m, v_in in (
            ("approach_slow_zone_m", c.approach_slow_zone_m, 0.0, c.approach_fast_m_s),
            (
                "approach_slow_zone_scanned_m",
                c.approach_slow_zone_scanned_m,
                SCAN_NEAR_M,
                scanned_in,
            ),
        ):
            v_zone = c.approach_slow_m_s
            coast_m = max(0.0, v_in - v_zone) * lag
            if zone < coast_m + margin_m:
                plus = f", plus the scan's {margin_m * 1000:.0f} mm" if margin_m else ""
                raise ValueError(
                    f"control.{name}: {zone} m is shorter than the feed's coast through the "
                    f"valves' lag, ({v_in:.4g} - {v_zone}) m/s x safety.valve_lag_s {lag} s = "
                    f"{coast_m:.4f} m{plus}: at least {coast_m + margin_m:.4f} m expected (or a "
                    "shorter valve lag)"
                )

    @functools.cached_property
    def screws_s(self) -> np.ndarray:
        """``(n, 6)`` screw axes in F_s at home, paper (A.2)–(A.7)."""
        return _readonly(np.array([j.screw for j in self.joints]))

    @functools.cached_property
    def M(self) -> np.ndarray:
        """Home pose of F_fs, paper (A.1)."""
        T = np.eye(4)
        T[:3, :3] = np.array(self.home.rotation)
        T[:3, 3] = self.home.position_m
        return _readonly(T)

    @functools.cached_property
    def origins_s(self) -> np.ndarray:
        """``(n, 3)`` home positions of the joint frames in F_s (for drawing and the URDF)."""
        return _readonly(np.array([j.origin_m for j in self.joints]))

    @functools.cached_property
    def q_min(self) -> np.ndarray:
        return _readonly(np.array([j.min for j in self.joints]))

    @functools.cached_property
    def q_max(self) -> np.ndarray:
        return _readonly(np.array([j.max for j in self.joints]))

    @property
    def joint_tolerance(self) -> np.ndarray:
        """θ_tol per joint of the chain: ``revolute_tolerance_rad`` or ``prismatic_tolerance_m``."""
        c = self.control
        tol = [
            c.revolute_tolerance_rad if j.type == "revolute" else c.prismatic_tolerance_m
            for j in self.joints
        ]
        return _readonly(np.array(tol))

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @functools.cached_property
    def boom_length_m(self) -> float:
        """The boom's length at home, lift pivot (joint 2) to the feeder joints (joint 5), in the
        vertical plane: the lever the boom's weight bends."""
        d = self.origins_s[4] - self.origins_s[1]
        return float(math.hypot(d[0], d[2]))

    @property
    def standoff_m(self) -> float:
        """Nominal distance from F_fs back from the collar: feeder front + approach clearance."""
        return self.feeder.slew_to_front_m + self.feeder.approach_clearance_m

    def joints_from_readings(self, readings: np.ndarray) -> np.ndarray:
        """The chain's joints from their encoder readings: ``(r − zero) / scale`` once
        calibrated, the readings themselves before."""
        r = np.asarray(readings, dtype=np.float64)
        cal = self.calibration
        if cal is None:
            return r
        return (r - np.asarray(cal.zero)) / np.asarray(cal.scale)

    def droop_rad(self, q: np.ndarray) -> tuple[Any, Any]:
        """The boom lift's and the feeder lift's droop at joints ``q`` (0 uncalibrated); ``q``
        one joint vector or rows of them."""
        cal = self.calibration
        return (0.0, 0.0) if cal is None else droop_rad(self.boom_length_m, cal.droop, q)

    def loaded(self, q: np.ndarray) -> np.ndarray:
        """The joints the boom's geometry takes at joints ``q`` (one vector or rows of them):
        the lifts plus their droop."""
        out = np.array(q, dtype=np.float64)
        d2, d5 = self.droop_rad(out)
        out[..., 1] += d2
        out[..., 4] += d5
        return out

    def unloaded(self, q_pose: np.ndarray) -> np.ndarray:
        """The joints to command so the drooping boom takes ``q_pose`` (inverse of
        :meth:`loaded`, by fixed point: the droop changes by µrad over the correction)."""
        q = np.array(q_pose, dtype=np.float64)
        for _ in range(5):
            d2, d5 = self.droop_rad(q)
            q[1], q[4] = q_pose[1] - d2, q_pose[4] - d5
        return q

    def pose(self, q: np.ndarray) -> np.ndarray:
        """``T_rig_fs`` at joints ``q``, droop included: eq. 1 at :meth:`loaded` joints."""
        return fk(self.screws_s, self.M, self.loaded(q))

    def feed_tilt_rad(self, x: np.ndarray, front_m: np.ndarray) -> np.ndarray:
        """The rotation (vector, rad, F_s) that the drilling feed force gives the feed axis ``x``
        with its front held at ``front_m``, as calibrated (0 without it)::

            δ = (a_p h + b_p) û + (a_y l + b_y) ẑ,   û = ẑ × x̂ / |ẑ × x̂|,
            h = (front − o)·ẑ,  l = (front − o)·û   (o: the boom lift's pivot at home)

        the force's lever about the lift is the front's height over its pivot, about the slew
        its offset across the feed."""
        cal = self.calibration
        if cal is None or not any(cal.feed_tilt):
            return np.zeros(3)
        a_p, b_p, a_y, b_y = cal.feed_tilt
        z = np.array([0.0, 0.0, 1.0])
        u = np.cross(z, x)
        if np.linalg.norm(u) < 1e-6:  # a vertical feed: no "across" (never a face hole)
            return np.zeros(3)
        u /= np.linalg.norm(u)
        rel = np.asarray(front_m, dtype=np.float64) - self.origins_s[1]
        return (a_p * float(rel @ z) + b_p) * u + (a_y * float(rel @ u) + b_y) * z

    def drilling_axis(self, x: np.ndarray, front_m: np.ndarray) -> np.ndarray:
        """The axis the hole is drilled along when the unloaded feed axis is ``x``: ``x̂``
        turned by ``δ`` (:meth:`feed_tilt_rad`), ``x̂' = e^{[δ]} x̂``."""
        x = np.asarray(x, dtype=np.float64)
        return turned(x, self.feed_tilt_rad(x, front_m))

    def aimed_axis(self, d: np.ndarray, collar_m: np.ndarray) -> np.ndarray:
        """The unloaded feed axis to aim so that the hole is drilled along ``d`` (inverse of
        :meth:`drilling_axis`, by fixed point, to 1e-13: δ changes little over the correction)."""
        d = np.asarray(d, dtype=np.float64) / np.linalg.norm(d)
        x = d.copy()
        for _ in range(20):
            x_next = turned(d, -self.feed_tilt_rad(x, collar_m))
            done = float(np.abs(x_next - x).max()) < 1e-13
            x = x_next
            if done:
                break
        return x

    def feeder_front_m(self, q: np.ndarray, q7_m: float) -> np.ndarray:
        """The feeder front (centraliser) in F_s of the drooped pose ``T(q)`` (:func:`front_of`)."""
        return front_of(self.pose(q), self.feeder.slew_to_front_m, q7_m)

    def ik_settings(self, stop: StopRule = StopRule.COLLAR) -> IKSettings:
        """The solver's settings from ``[ik]``: the same fields (``IKConfig`` adds the checks and
        the reasons the rig file must give; tests/controller/test_rig_model.py keeps them equal)."""
        own = {f.name for f in dataclasses.fields(IKSettings)} - {"stop"}
        return IKSettings(stop=stop, **{name: getattr(self.ik, name) for name in own})


def turned(v: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """``v`` turned by the rotation vector ``rotvec`` (Rodrigues)."""
    th = float(np.linalg.norm(rotvec))
    if th < 1e-15:
        return np.array(v, dtype=np.float64)
    k = rotvec / th
    return v * math.cos(th) + np.cross(k, v) * math.sin(th) + k * float(k @ v) * (1 - math.cos(th))


def droop_rad(
    boom_length_m: float, c: tuple[float, float, float, float], q: np.ndarray
) -> tuple[Any, Any]:
    """The boom lift's and the feeder lift's droop at joints ``q`` (one vector, or rows of
    them: then one droop per row), with ``L`` the boom length (``boom_length_m`` at home plus
    θ3)::

        δθ2 = (c1 L + c2 L²) cos θ2 + c3 cos(θ2 + θ5),   δθ5 = c4 cos(θ2 + θ5)
    """
    q = np.asarray(q, dtype=np.float64)
    L = boom_length_m + q[..., 2]
    level = np.cos(q[..., 1] + q[..., 4])
    return (c[0] * L + c[1] * L * L) * np.cos(q[..., 1]) + c[2] * level, c[3] * level


def _loc(loc: tuple[int | str, ...], data: object) -> str:
    """``joints[2] (boom_telescope).max`` from pydantic's location tuple."""
    out = ""
    node = data
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
            node = node[part] if isinstance(node, list) and part < len(node) else None
            if isinstance(node, dict) and isinstance(node.get("name"), str):
                out += f" ({node['name']})"
        else:
            out += f".{part}" if out else str(part)
            node = node.get(part) if isinstance(node, dict) else None
    return out


def parse_rig(text: str, source: str = "<rig>") -> RigModel:
    """Validate rig-file TOML text; :class:`RigFileError` names ``source`` and every bad field."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RigFileError(f"{source}: not valid TOML: {exc}") from exc
    try:
        return RigModel.model_validate(data)
    except ValidationError as exc:
        msgs = []
        for err in exc.errors():
            msg = err["msg"].removeprefix("Value error, ")
            if err["type"] == "missing" and source != DEFAULT_RIG_PATH.name:
                # a rig file made before this field existed (a calibrated copy, say)
                msg += f" (the packaged {DEFAULT_RIG_PATH.name} has it, with its reason: copy both)"
            where = _loc(tuple(err["loc"]), data)
            msgs.append(f"{source}: {where}: {msg}" if where else f"{source}: {msg}")
        raise RigFileError("\n".join(msgs)) from exc


def load_rig(path: str | Path | None = None) -> RigModel:
    """Load a rig file; with no path, the packaged ZETA X, parsed once per process."""
    if path is None:
        return _default_rig()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RigFileError(f"{p}: cannot read rig file: {exc}") from exc
    return parse_rig(text, str(p))


@functools.cache
def _default_rig() -> RigModel:
    return parse_rig(DEFAULT_RIG_PATH.read_text(encoding="utf-8"), str(DEFAULT_RIG_PATH.name))
