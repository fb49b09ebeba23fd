"""The simulated hydraulic ZETA X: valves in, joints, contact and drilling out, and the truth kept.

Per joint, each step ``dt``::

    u' = sign(u) (|u| − d) / (1 − d)  if |u| > d  (deadband d; u = valve / 10000)
    v_cmd = u' · k · v_valve_max       (k: the true valve gain; saturates at |u| = 1)
    v_cmd = drift                      with the valve closed (gravity sag through leakage)
    v ← v + (v_cmd − v) dt / τ         (first-order lag)
    θ ← θ + v dt, held at the end stops

The feeder telescope stops on the rock: the front's travel along the feed axis is cut by a ray
cast against the face mesh from the true pose (which includes the boom's droop). On first
contact the front slides sideways where the rock's slope exceeds the friction angle, more the
faster it arrived; down the slope, so the rock is then farther along the axis, and the feed
pressure builds only once the telescope has followed it there (the front seated on the rock). The rock drill advances in air at its carriage speed and in rock at the
penetration rate (only with percussion and rotation on). Every hole's true collar (where the bit
entered) and toe (collar + depth along the true feed axis under the feed force, the front held
at the collar) are recorded.

Encoders report the joints quantised with noise; they never see the droop or the slip. The
machine dumps the valves' pilot pressure (every spool centres, a stuck one too, and the
load-holding valves lock the cylinders: the joints stop with ``lock_lag_s``) when its e-stop is
pressed, when it is in manual, when the controller withdraws its motion enable, or when the
controller's heartbeat stops for longer than its timeout.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.boom import Boom
from sim.face import RockFace
from sim.params import SimParams

VALVE_MAX = 10000.0


BOOM_MOVING = 0.005
"""rad/s or m/s: a joint faster than this moves the bit sideways by 5 cm/s at 10 m (a holding
servo moves its joints by far less)."""


@dataclass(eq=False)
class DrilledHoleTruth:
    collar_m: np.ndarray
    axis: np.ndarray
    depth_m: float = 0.0

    @property
    def toe_m(self) -> np.ndarray:
        return self.collar_m + self.depth_m * self.axis


@dataclass
class Faults:
    """Switches for tests."""

    frozen_sensors: bool = False
    heartbeat_stopped: bool = False
    stuck_valves: dict[int, float] = field(default_factory=dict)
    estop: bool = False
    manual: bool = False
    silent: bool = False
    """The CAN cable is cut: the machine sends nothing."""
    missing_frames: frozenset[str] = frozenset()
    """Feedback frames the machine stops sending (one sensor node down)."""
    encoder_offsets: dict[int, float] = field(default_factory=dict)
    """Axis 0–7 (joints 1–7, rock drill) → rad or m added to its reading (an encoder jump)."""
    drill_stuck: bool = False
    """The bit is jammed in the rock: the rock drill cannot move along the feed."""


@dataclass
class Sensors:
    q: np.ndarray
    """Joints 1–7, quantised with noise."""
    rock_drill_m: float
    feed_pressure_bar: float
    contact: bool
    estop: bool
    hydraulics_on: bool
    auto_mode: bool
    alive: int


class SimRig:
    def __init__(
        self,
        boom: Boom,
        face: RockFace,
        params: SimParams,
        seed: int = 0,
        q0: np.ndarray | None = None,
    ) -> None:
        self.boom, self.face, self.p = boom, face, params
        self.rng = np.random.default_rng(seed)
        self.t_s = 0.0
        self.q = np.zeros(7) if q0 is None else np.array(q0, dtype=np.float64)
        self.v = np.zeros(7)
        self.r = 0.0
        self.valves = np.zeros(8)
        self.percussion = self.rotation = self.flushing = False
        self.faults = Faults()
        self.alive = 0
        self._ctrl_alive: int | None = None
        self._ctrl_alive_t = -1e9
        self.motion_enable = False
        self.contact = False
        self._r_contact = 0.0
        self._slip = np.zeros(3)
        self.contact_speeds_m_s: list[float] = []
        """The truth kept: the feeder telescope's speed at each contact with the rock."""
        self._give = 0.0
        """How far the front's seat gives on this touch before the feed pressure builds."""
        self.slides_m: list[float] = []
        """The truth kept: how far the front slid sideways at each contact (0: it bit)."""
        self._pose_q: np.ndarray | None = None
        self._pose = np.eye(4)
        self._hit: tuple[float, np.ndarray] | None = None
        self.current: DrilledHoleTruth | None = None
        self.drilled: list[DrilledHoleTruth] = []
        self.collisions = 0
        self.bit_dragged_s = 0.0
        """Seconds the boom moved (any joint over 5 mrad/s or 5 mm/s) while the bit was in the
        rock or in its hole: a real bit would bend its rod or jam there."""
        self._frozen: Sensors | None = None

    # ----- inputs --------------------------------------------------------------------------
    def set_valves(self, valves: np.ndarray) -> None:
        self.valves = np.clip(np.asarray(valves, dtype=np.float64), -VALVE_MAX, VALVE_MAX)

    def set_drill(self, percussion: bool, rotation: bool, flushing: bool) -> None:
        self.percussion, self.rotation, self.flushing = percussion, rotation, flushing

    def controller_alive(self, alive: int, motion_enable: bool = False) -> None:
        if alive != self._ctrl_alive:
            self._ctrl_alive, self._ctrl_alive_t = alive, self.t_s
        self.motion_enable = motion_enable

    @property
    def hydraulics_on(self) -> bool:
        return not self.faults.estop

    def valves_live(self) -> bool:
        hb_ok = self.t_s - self._ctrl_alive_t <= self.p.safety.controller_heartbeat_timeout_s
        return self.hydraulics_on and self.motion_enable and not self.faults.manual and hb_ok

    # ----- physics -------------------------------------------------------------------------
    def pose(self) -> np.ndarray:
        # Recompute when a joint moved 20 µrad (0.2 mm at 10 m) or 20 µm: the drift and the
        # encoder noise would otherwise force it every step.
        if self._pose_q is None or np.abs(self._pose_q - self.q[:6]).max() > 2e-5:
            self._pose_q = self.q[:6].copy()
            self._pose = self.boom.pose(self.q)
            self._hit = None
        return self._pose

    def _front_hit(self) -> tuple[float, np.ndarray]:
        """Distance from the front at θ7 = 0 (plus any slip) to the rock, along the feed axis."""
        T = self.pose()
        if self._hit is None:
            origin = T[:3, 3] + self.boom.slew_to_front_m * T[:3, 0] + self._slip
            self._hit = self.face.hit(origin, T[:3, 0]) or (np.inf, -T[:3, 0])
        return self._hit

    def step(self, dt: float) -> None:
        self.t_s += dt
        valves = self.valves.copy()
        for j, stuck in self.faults.stuck_valves.items():
            valves[j] = stuck
        live = self.valves_live()
        if not live:
            valves[:] = 0.0  # no pilot pressure: every spool centres
        pv = self.p.valves
        u = valves[:7] / VALVE_MAX
        mag = np.clip((np.abs(u) - pv.deadband) / (1 - pv.deadband), 0.0, 1.0)
        v_cmd = np.where(
            np.abs(u) > pv.deadband,
            np.sign(u) * mag * pv.velocity_scale * self.boom.valve_velocity_max,
            np.array(pv.drift) if self.hydraulics_on else 0.0,
        )
        if not self.hydraulics_on:
            v_cmd[:] = 0.0
        self.v += (v_cmd - self.v) * min(1.0, dt / (pv.lag_s if live else pv.lock_lag_s))
        q_new = self.q + self.v * dt
        lo = self.boom.q_min - pv.mechanical_margin
        hi = self.boom.q_max + pv.mechanical_margin
        lo[6], hi[6] = self.boom.q_min[6], self.boom.q_max[6]
        stopped = (q_new < lo) | (q_new > hi)
        self.v[stopped] = 0.0
        self.q = np.clip(q_new, lo, hi)
        self._contact_and_slip()
        self._rock_drill(valves[7] / VALVE_MAX, dt)
        if np.abs(self.v[:6]).max() > BOOM_MOVING and self.q[6] + self.r > self._front_hit()[0]:
            self.bit_dragged_s += dt

    def _contact_and_slip(self) -> None:
        h, nrm = self._front_hit()
        if self.q[6] >= h:
            if not self.contact:
                self.contact = True
                self._r_contact = self.r  # the bit is at the rock now; depth counts from here
                self.contact_speeds_m_s.append(max(self.v[6], 0.0))
                self._slip_on_contact(nrm, max(self.v[6], 0.0))
                self.slides_m.append(float(np.linalg.norm(self._slip)))
                self._give = float(self.rng.uniform(*self.p.rock_drill.seat_give_m))
                h, nrm = self._front_hit()
            if self.q[6] >= h + self._give:  # the seat has given all it gives
                self.q[6] = h + self._give
                self.v[6] = min(self.v[6], 0.0)
        elif self.contact and self.q[6] < h - 0.02 and (self.v[6] < 0 or not self._slip.any()):
            # off the rock: pulled back 2 cm from it (a front that slid down a facet stays on
            # it, however far the rock now stands, until the feed pulls it back)
            self.contact = False
            self._slip[:] = 0.0
            self._hit = None
            self.finish_hole()
        elif not self.contact and h < 0.0:
            self.collisions += 1

    def _slip_on_contact(self, nrm: np.ndarray, v_contact: float) -> None:
        """Lateral slide of the front: toward the lateral part of the rock's normal, if steep."""
        x = self.pose()[:3, 0]
        cos_a = float(-nrm @ x)
        lateral = nrm - (nrm @ x) * x
        tan_a = float(np.linalg.norm(lateral)) / max(cos_a, 1e-6)
        fp = self.p.face
        if tan_a <= fp.friction or np.linalg.norm(lateral) < 1e-9:
            return
        s = min(
            fp.slip_max_m,
            fp.slip_gain_m * (tan_a - fp.friction) * v_contact / fp.slip_reference_speed_m_s,
        )
        self._slip = s * lateral / np.linalg.norm(lateral)
        self._hit = None

    def _rock_drill(self, u: float, dt: float) -> None:
        pr = self.p.rock_drill
        v = u * pr.air_speed_m_s if abs(u) > self.p.valves.deadband else 0.0
        if not self.hydraulics_on or not self.valves_live() or self.faults.drill_stuck:
            v = 0.0
        if v > 0 and self.contact:
            # The bit sits at the front: once in contact every forward metre is in rock.
            v = min(v, pr.penetration_m_s if (self.percussion and self.rotation) else 0.0)
        self.r = float(np.clip(self.r + v * dt, 0.0, self.boom.stroke_m))
        if self.contact and self.r - self._r_contact > 0.005:
            T = self.pose()
            if self.current is None:
                h, _ = self._front_hit()
                origin = T[:3, 3] + self.boom.slew_to_front_m * T[:3, 0] + self._slip
                collar = origin + h * T[:3, 0]
                # Re-entering a hole already started (a restart mid-hole) deepens that hole.
                again = [d for d in self.drilled if np.linalg.norm(d.collar_m - collar) < 0.05]
                if again:
                    self.drilled = [d for d in self.drilled if d is not again[0]]
                    self.current = again[0]
                else:  # drilled along the feed as the feed force bends the boom
                    axis = self.boom.loaded_pose(self.q, collar)[:3, 0]
                    self.current = DrilledHoleTruth(collar, axis)
            self.current.depth_m = max(self.current.depth_m, self.r - self._r_contact)
        if not self.contact:
            self.finish_hole()

    def finish_hole(self) -> None:
        """Close the hole being drilled into :attr:`drilled` (the bit left it, or the run ends)."""
        if self.current is not None:
            self.drilled.append(self.current)
            self.current = None

    def bit_tip_m(self) -> np.ndarray:
        """The truth: the bit in F_s, at the feeder front plus the rock drill's travel along the
        true feed axis (the droop and any slip included)."""
        T = self.pose()
        x = T[:3, 0]
        return T[:3, 3] + (self.boom.slew_to_front_m + self.q[6] + self.r) * x + self._slip

    # ----- outputs -------------------------------------------------------------------------
    def sensors(self) -> Sensors:
        if not self.faults.heartbeat_stopped:
            self.alive = (self.alive + 1) % 256
        if self.faults.frozen_sensors and self._frozen is not None:
            return Sensors(
                **{**self._frozen.__dict__, "alive": self.alive, "estop": self.faults.estop}
            )
        e = self.p.encoders
        read = np.concatenate([self.boom.readings(self.q), self.q[6:]])
        noisy = read + self.rng.normal(0.0, e.noise_sigma, 7) if e.noise_sigma > 0 else read
        q_meas = np.round(noisy / e.resolution) * e.resolution
        r_meas = round(self.r / e.resolution) * e.resolution
        for j, offset in self.faults.encoder_offsets.items():
            if j < 7:
                q_meas[j] += offset
            else:
                r_meas += offset
        pr = self.p.rock_drill
        seated = self.contact and self.q[6] >= self._front_hit()[0] + self._give - 1e-4
        pressure = (
            (pr.contact_pressure_bar if self.valves[6] > 0 else 0.5 * pr.contact_pressure_bar)
            if seated
            else pr.idle_pressure_bar
        )
        s = Sensors(
            q_meas,
            r_meas,
            pressure,
            self.contact,
            self.faults.estop,
            self.hydraulics_on,
            not self.faults.manual,
            self.alive,
        )
        self._frozen = s
        return s
