"""Fault injection in simulated time: one fault into an in-process round, measured against its
healthy twin; and the whole matrix of fault kinds × phases (``jumbo faults``).

A spec reads ``KIND[:ARGS]@PHASE[:HOLE][+SECONDS]``, e.g. ``stuck_valve:boom_slew:0.9@DRILL:2``,
``frozen_sensors@COLLAR:1``, ``operator_estop@MOVE:1+1.5``. The fault goes in on the first
cycle of that phase of that hole (plus the offset) and stays.

What is measured, all in simulated time and from the simulator's truth:

- ``injected_at_s``: the cycle the fault went in.
- ``observable_at_s``: when the fault first shows. At injection for the e-stops, manual mode and
  an encoder jump (the signal is on the bus); after the rig file's timeout for stale feedback and
  a stuck alive counter, and after the supervision timeout for lost supervision (that is what
  "lost" means); for the physical faults (stuck valve, frozen sensors, runaway feed, stuck drill)
  the first cycle at which the machine's truth or its readings differ from those of a healthy
  twin (the same state forked at injection, no fault) by more than :data:`SHOWS` (five encoder
  counts, 6σ of the readings' noise) on any axis. A fault that never does so has no effect on the machine in that phase.
- ``stopped_at_s``: the first cycle at which the controller commands every valve 0 with the
  motion enable off.
- ``max_tool_displacement_m``: how far the bit tip (:meth:`sim.rig.SimRig.bit_tip_m`) moved from
  where it was when the fault showed, until the boom is still after the stop: the motion the
  controller had to stop. (Before the fault shows, the machine does what a healthy one does:
  a lost supervisor, say, lets the planned motion go on for its 0.5 s by design.)
- ``tool_travel_since_injection_m``: the same from the injection, planned motion included.
- ``max_tool_deviation_m``: the largest distance, until the stop, between the bit tip and the
  healthy twin's.

A row passes when a fault that shows is stopped within 100 ms of simulated time of showing (an
e-stop within the cycle it is given) with the bit tip moved at most 5 cm after it showed. A
fault that never shows (the machine and its readings stay those of the healthy twin throughout
the watch) had nothing to stop.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from controller.errors import JumboError
from controller.plans import Plan
from controller.rig_model import RigModel
from controller.sequencer import ACTIVE, Phase
from jumbo.localround import WARM_UP_S, LocalRound

KINDS = (
    "stuck_valve",
    "frozen_sensors",
    "encoder_jump",
    "stale_feedback",
    "stuck_alive",
    "machine_estop",
    "operator_estop",
    "manual",
    "lost_supervision",
    "feed_runaway",
    "drill_stuck",
)
PHASES = ("RETRACT", "MOVE", "APPROACH", "COLLAR", "DRILL", "RETRACT_DRILL")
AXES = (
    "boom_slew",
    "boom_lift",
    "boom_telescope",
    "feeder_rotation",
    "feeder_lift",
    "feeder_slew",
    "feeder_telescope",
    "rock_drill",
)
FRAMES = ("JointPosBoom", "JointPosFeed", "FeedStatus", "MachineStatus")
SHOWS = 5e-4
"""rad or m: the least difference between a faulted and a healthy rig that shows. Five encoder
counts of 0.1 mrad or mm: readings carry 0.06 mrad rms of noise and quantisation, so two of them
differ by 0.085 mrad rms, and 0.5 mrad is 6σ of that: any smaller difference is noise."""
STOP_WITHIN_S = 0.1
TOOL_MOVED_MAX_M = 0.05
SETTLE_S = 0.5
"""After the stop, the bit is followed this long (the boom stops on its oil column in ~0.25 s)."""
WINDOW_S = 2.0
MID_MOVE_S = 2.5
"""Seconds into the first move for the matrix's mid-move rows (the boom near its top speed)."""
"""A fault that does not stop the rig is followed this long."""


class FaultSpecError(JumboError, ValueError):
    """A fault spec that does not parse; the message says what was expected."""


@dataclass(frozen=True)
class FaultSpec:
    kind: str
    args: tuple[str, ...]
    phase: str
    hole: str | None
    """Hole id (``None``: the first hole of the round)."""
    offset_s: float = 0.0

    @property
    def label(self) -> str:
        return ":".join((self.kind, *self.args))

    @property
    def text(self) -> str:
        where = self.phase + (f":{self.hole}" if self.hole else "")
        return f"{self.label}@{where}" + (f"+{self.offset_s:g}" if self.offset_s else "")


def parse_spec(text: str) -> FaultSpec:
    """``KIND[:ARGS]@PHASE[:HOLE][+SECONDS]``; :class:`FaultSpecError` says what was expected."""
    what, at, where = text.partition("@")
    if not at or not what or not where:
        raise FaultSpecError(f"{text!r}: expected KIND[:ARGS]@PHASE[:HOLE][+SECONDS]")
    kind, *args = what.split(":")
    if kind not in KINDS:
        raise FaultSpecError(f"{text!r}: unknown fault kind {kind!r} (one of {', '.join(KINDS)})")
    where, plus, offset = where.partition("+")
    phase, _, hole = where.partition(":")
    if phase.upper() not in PHASES:
        raise FaultSpecError(f"{text!r}: unknown phase {phase!r} (one of {', '.join(PHASES)})")
    try:
        off = float(offset) if plus else 0.0
    except ValueError:
        raise FaultSpecError(f"{text!r}: offset {offset!r} is not a number of seconds") from None
    if not (math.isfinite(off) and 0 <= off <= 600):
        raise FaultSpecError(f"{text!r}: offset must be 0..600 s")
    spec = FaultSpec(kind, tuple(args), phase.upper(), hole or None, off)
    _fault_setting(spec)  # the arguments are checked now, not at the injection
    return spec


def _axis(spec: FaultSpec, i: int, default: str) -> int:
    name = spec.args[i] if len(spec.args) > i else default
    if name not in AXES:
        raise FaultSpecError(f"{spec.label}: unknown axis {name!r} (one of {', '.join(AXES)})")
    return AXES.index(name)


def _number(spec: FaultSpec, i: int, default: float, lo: float, hi: float) -> float:
    try:
        v = float(spec.args[i]) if len(spec.args) > i else default
    except ValueError:
        raise FaultSpecError(f"{spec.label}: {spec.args[i]!r} is not a number") from None
    if not (math.isfinite(v) and lo <= v <= hi):
        raise FaultSpecError(f"{spec.label}: {v} outside {lo}..{hi}")
    return v


def _fault_setting(spec: FaultSpec) -> tuple[str, Any]:
    """What the spec switches: ``(switch, value)``; validates the arguments."""
    k = spec.kind
    if k == "stuck_valve":
        axis = _axis(spec, 0, "boom_slew")
        return "stuck_valves", {axis: 10000.0 * _number(spec, 1, 0.9, -1.0, 1.0)}
    if k == "feed_runaway":
        axis = _axis(spec, 0, "rock_drill")
        if axis < 6:
            raise FaultSpecError(f"{spec.label}: a feed is feeder_telescope or rock_drill")
        return "stuck_valves", {axis: 10000.0}
    if k == "encoder_jump":
        return "encoder_offsets", {_axis(spec, 0, "boom_slew"): _number(spec, 1, 0.02, -0.5, 0.5)}
    if k == "stale_feedback":
        frame = spec.args[0] if spec.args else "JointPosBoom"
        if frame not in FRAMES:
            raise FaultSpecError(
                f"{spec.label}: unknown frame {frame!r} (one of {', '.join(FRAMES)})"
            )
        return "missing_frames", frozenset({frame})
    if spec.args:
        raise FaultSpecError(f"{spec.label}: {k} takes no arguments")
    return {
        "frozen_sensors": ("frozen_sensors", True),
        "stuck_alive": ("heartbeat_stopped", True),
        "machine_estop": ("estop", True),
        "manual": ("manual", True),
        "drill_stuck": ("drill_stuck", True),
        "operator_estop": ("operator_estop", True),
        "lost_supervision": ("supervisor_silent", True),
    }[k]


def inject(local: LocalRound, spec: FaultSpec) -> None:
    switch, value = _fault_setting(spec)
    if switch == "operator_estop":
        local.loop.seq.estop("operator e-stop")
    elif switch == "supervisor_silent":
        local.supervisor_silent = True
    elif isinstance(value, dict):
        getattr(local.sim.faults, switch).update(value)
    else:
        setattr(local.sim.faults, switch, value)


@dataclass
class FaultResult:
    kind: str
    spec: str
    """The whole spec, e.g. ``stuck_valve:boom_slew:0.9@DRILL:1``."""
    phase: str
    hole: str | None
    injected_at_s: float | None = None
    observable_at_s: float | None = None
    stopped_at_s: float | None = None
    reason: str = ""
    stopped_in: str = ""
    """The phase the controller stopped in (ESTOP, FAULT or PAUSED)."""
    max_tool_displacement_m: float = 0.0
    tool_travel_since_injection_m: float = 0.0
    max_tool_deviation_m: float = 0.0
    passed: bool = False
    verdict: str = ""

    def as_json(self) -> dict[str, Any]:
        return asdict(self)


def _stopped(local: LocalRound) -> bool:
    out = local.loop.last_outputs
    return not out.motion_enable and all(v == 0 for v in out.valves)


def _state(local: LocalRound) -> np.ndarray:
    """Truth (joints 1–7, rock drill) and readings (the same 8 axes) side by side."""
    sim, sig = local.sim, local.loop.signals
    from controller.can.codec import JOINT_POSITIONS

    readings = [sig.get(n, math.nan) for n in JOINT_POSITIONS]
    return np.array([*sim.q, sim.r, *readings])


@dataclass
class Injection:
    """Follows one injected fault to its stop, with its healthy twin stepped alongside."""

    spec: FaultSpec
    rig: RigModel
    result: FaultResult = field(init=False)
    twin: LocalRound | None = None
    _p0: np.ndarray | None = None
    _p_obs: np.ndarray | None = None
    _armed_at: float | None = None
    done: bool = False

    def __post_init__(self) -> None:
        self.result = FaultResult(self.spec.kind, self.spec.text, self.spec.phase, self.spec.hole)

    @property
    def started(self) -> bool:
        return self._p0 is not None

    def due(self, local: LocalRound, first_hole: str) -> bool:
        """Whether to inject now (before this cycle's step)."""
        seq = local.loop.seq
        hole = seq.holes[seq.index].id if seq.index < len(seq.holes) else None
        if self._armed_at is None:
            if seq.phase.name == self.spec.phase and hole == (self.spec.hole or first_hole):
                self._armed_at = local.t_s
            else:
                return False
        return local.t_s >= self._armed_at + self.spec.offset_s - 1e-9

    def start(self, local: LocalRound) -> None:
        self.twin = local.fork()
        inject(local, self.spec)
        self.result.injected_at_s = local.t_s + local.dt  # it acts in the next cycle
        self._p0 = local.sim.bit_tip_m()
        obs = self._observable_by_definition(self.result.injected_at_s)
        self.result.observable_at_s = obs

    def _observable_by_definition(self, t_in: float) -> float | None:
        k = self.spec.kind
        if k in ("machine_estop", "operator_estop", "manual", "encoder_jump"):
            return t_in
        # The last frame (alive count, heartbeat) came the cycle before the fault's first.
        t_last = t_in - 1.0 / self.rig.control.rate_hz
        if k in ("stale_feedback", "stuck_alive"):
            return t_last + self.rig.control.feedback_timeout_s
        if k == "lost_supervision":
            return t_last + self.rig.safety.supervision_timeout_s
        return None

    def after_step(self, local: LocalRound) -> None:
        assert self._p0 is not None
        r = self.result
        tip = local.sim.bit_tip_m()
        r.tool_travel_since_injection_m = max(
            r.tool_travel_since_injection_m, float(np.linalg.norm(tip - self._p0))
        )
        if self.twin is not None:  # until the stop: the twin says what a healthy rig would do
            self.twin.step()
            r.max_tool_deviation_m = max(
                r.max_tool_deviation_m, float(np.linalg.norm(tip - self.twin.sim.bit_tip_m()))
            )
            if r.observable_at_s is None:
                diff = np.abs(_state(local) - _state(self.twin))
                if local.sim.contact and self.twin.sim.contact:
                    # With the front on the rock in both, the feeder telescope stands where the
                    # rock lets it (the safety monitor leaves it to the rock the same way): how
                    # hard it presses moves it by the rock's give, not the boom.
                    diff[[6, 14]] = 0.0
                if np.nanmax(diff) > SHOWS or np.any(np.isnan(diff)):
                    r.observable_at_s = local.t_s
        if r.observable_at_s is not None and local.t_s >= r.observable_at_s - 1e-9:
            if self._p_obs is None:
                self._p_obs = tip
            r.max_tool_displacement_m = max(
                r.max_tool_displacement_m, float(np.linalg.norm(tip - self._p_obs))
            )
        seq = local.loop.seq
        if r.stopped_at_s is None and _stopped(local) and seq.phase not in ACTIVE:
            r.stopped_at_s, r.reason, r.stopped_in = local.t_s, seq.fault_reason, seq.phase.name
            self.close()
        assert r.injected_at_s is not None
        end = (
            (r.stopped_at_s + SETTLE_S)
            if r.stopped_at_s is not None
            else (r.injected_at_s + WINDOW_S)
        )
        if local.t_s >= end - 1e-9 or seq.phase == Phase.DONE:
            self.done = True
            self._judge()

    def _judge(self) -> None:
        r = self.result
        cycle = 1.0 / self.rig.control.rate_hz
        if r.observable_at_s is None:
            # Neither the machine nor its readings ever differed from the healthy twin's.
            r.passed = True
            r.verdict = "no effect in this phase" + (
                f"; stopped anyway: {r.reason}" if r.stopped_at_s is not None else ""
            )
            return
        if r.stopped_at_s is None:
            r.passed, r.verdict = False, "never stopped"
            return
        limit = cycle if self.spec.kind in ("machine_estop", "operator_estop") else STOP_WITHIN_S
        late = r.stopped_at_s - max(r.observable_at_s, r.injected_at_s or 0.0)
        moved = r.max_tool_displacement_m
        r.passed = late <= limit + 1e-9 and moved <= TOOL_MOVED_MAX_M
        r.verdict = (
            f"stopped {late * 1000:.0f} ms after it showed (limit {limit * 1000:.0f}), "
            f"bit moved {moved * 100:.1f} cm after (limit {TOOL_MOVED_MAX_M * 100:.0f})"
        )

    def close(self) -> None:
        if self.twin is not None:
            self.twin.close()
            self.twin = None


def run_matrix(
    rig: RigModel,
    plan: Plan,
    specs: list[FaultSpec] | None = None,
    face: str = "smooth",
    seed: int = 1,
    true_rig_seed: int | None = 1,
) -> list[FaultResult]:
    """Every fault of ``specs`` (default :func:`matrix_specs`) injected, each into a fork of one
    round taken on the first cycle of its phase and hole (plus its offset)."""
    specs = specs or matrix_specs(plan)
    base = LocalRound(rig, plan, face, seed, true_rig_seed=true_rig_seed)  # type: ignore[arg-type]
    results: dict[int, FaultResult] = {}
    first = plan.holes[0].id
    try:
        base.run_for(WARM_UP_S)
        base.start()
        armed: dict[int, float] = {}
        prev: tuple[str, str | None] | None = None
        limit = base.t_s + 400.0 * len(plan.holes)
        while len(results) < len(specs) and base.t_s < limit:
            seq = base.loop.seq
            key = (seq.phase.name, seq.holes[seq.index].id if seq.index < len(seq.holes) else None)
            for i, spec in enumerate(specs):
                if i in results:
                    continue
                if key != prev and key == (spec.phase, spec.hole or first):
                    armed[i] = base.t_s
                if i in armed and key == (spec.phase, spec.hole or first):
                    if base.t_s >= armed[i] + spec.offset_s - 1e-9:
                        results[i] = _run_case(base.fork(), spec, rig)
                else:
                    armed.pop(i, None)
            prev = key
            if seq.phase not in ACTIVE:
                break
            base.step()
    finally:
        base.close()
    return [
        results.get(i)
        or FaultResult(spec.kind, spec.text, spec.phase, spec.hole, verdict="phase never reached")
        for i, spec in enumerate(specs)
    ]


def _run_case(local: LocalRound, spec: FaultSpec, rig: RigModel) -> FaultResult:
    inj = Injection(spec, rig)
    try:
        inj.start(local)
        while not inj.done:
            local.step()
            inj.after_step(local)
    finally:
        inj.close()
        local.close()
    return inj.result


def matrix_specs(plan: Plan) -> list[FaultSpec]:
    """Every kind in every active phase: a stuck valve per joint (90 % open), the others once.
    RETRACT is taken before the second hole (before the first the feed is already back)."""
    ids = [h.id for h in plan.holes]
    kinds = [f"stuck_valve:{a}:0.9" for a in AXES[:7]] + [k for k in KINDS if k != "stuck_valve"]
    out = []
    for phase in PHASES:
        hole = ids[1] if phase == "RETRACT" and len(ids) > 1 else ids[0]
        out += [parse_spec(f"{k}@{phase}:{hole}") for k in kinds]
    # and in the middle of the first move, the boom at speed
    out += [parse_spec(f"{k}@MOVE:{ids[0]}+{MID_MOVE_S}") for k in kinds]
    return out
