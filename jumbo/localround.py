"""A whole round in one process: the simulated rig and the controller on one python-can bus.

``jumbo round --in-process`` runs on it. Like every module of ``jumbo/`` it may import both the
controller and the simulator, and it wires the two together only through CAN frames on a
python-can ``virtual`` channel, exactly as separate processes would. Time is simulated: each cycle steps the
rig's physics by ``dt`` and then ticks the controller at the same simulated time; ``speed`` > 0
paces the loop at that multiple of real time, 0 runs as fast as it can.
"""

from __future__ import annotations

import copy
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from controller import wire
from controller.can.bus import CanConfig, CanPort
from controller.control_loop import ControlLoop
from controller.facescan import load_scan, scan_fields
from controller.plans import Plan
from controller.rig_model import RigModel
from controller.sequencer import ACTIVE, HoleTarget, Phase, Sequencer
from controller.tolerance import tolerance_fields
from sim.boom import load_boom
from sim.canio import SimCanNode, open_bus
from sim.face import FaceKind, build_face
from sim.params import SimParams, load_params
from sim.rig import SimRig
from sim.scan import face_scan, write_scan
from sim.survey import as_drilled

WARM_UP_S = 0.2


class Watcher(Protocol):
    """Something that follows a round from a moment on (a fault injection)."""

    @property
    def started(self) -> bool: ...

    done: bool

    def due(self, local: LocalRound, first_hole: str) -> bool: ...
    def start(self, local: LocalRound) -> None: ...
    def after_step(self, local: LocalRound) -> None: ...


@dataclass
class RoundResult:
    status: str
    """``done``, ``aborted``, ``fault: …`` or ``timeout``."""
    drilled: list[str]
    skipped: list[dict[str, str]]
    events: list[dict[str, Any]]
    as_drilled: dict[str, Any]
    sim_time_s: float
    wall_time_s: float
    cycles: int
    cycle_wall_s: list[float] = field(repr=False, default_factory=list)


@dataclass
class LocalRound:
    """Controller + simulated rig on one virtual CAN channel, stepped together."""

    rig: RigModel
    plan: Plan
    face: FaceKind = "smooth"
    seed: int = 1
    params: SimParams | None = None
    true_rig_seed: int | None = 1
    """Which simulated machine as built (``sim/truth.py``); ``None``: exactly as drawn."""
    scan_file: Path | None = None
    """If given, the simulated scanner writes its face scan there (``sim/scan.py``) and the
    round's holes are given the scanned rock's place on their axes from that file
    (``controller/facescan.py``), as a console would from a real scan."""
    paper_faithful: bool = False
    """The controller runs the paper's strictly sequential Algorithm 1 (no overlapped phases)."""
    registration_sigma_m: dict[str, float] = field(default_factory=dict)
    """The registration's 1σ at each hole's collar, for the verdict at contact (a plan brought
    into the rig frame by a survey; none for a rig-frame plan)."""

    def __post_init__(self) -> None:
        if self.plan.frame != "rig":
            raise ValueError("LocalRound needs the plan in the rig frame (register it first)")
        self.params = self.params or load_params()
        self.channel = channel = f"jumbo-{uuid.uuid4().hex[:8]}"
        self._sim_bus = open_bus("virtual", channel)
        boom = load_boom(
            self.params.deflection, true_rig=self.params.true_rig, true_rig_seed=self.true_rig_seed
        )
        rock = build_face(
            self.plan.collars_m(), self.plan.toes_m(), self.face, self.params.face, self.seed
        )
        self.sim = SimRig(boom, rock, self.params, seed=self.seed)
        if self.scan_file is not None:
            sv = self.params.survey
            write_scan(
                self.scan_file, face_scan(rock, sv.scan_spacing_m, sv.scan_noise_sigma_m, self.seed)
            )
        self.node = SimCanNode(self.sim, self._sim_bus)
        self.port = CanPort(CanConfig("virtual", channel))
        self.loop = ControlLoop(
            self.rig, self.port, Sequencer(self.rig, paper_faithful=self.paper_faithful)
        )
        self.dt = 1.0 / self.rig.control.rate_hz
        self.t_s = 0.0
        self.cycles = 0
        self.supervisor_heartbeat_s: float | None = 0.0
        """When this process, the round's supervisor, last beat (simulated time)."""
        self.supervisor_silent = False

    def step(self) -> None:
        self.t_s += self.dt
        self.node.step(self.dt)
        if not self.supervisor_silent:
            self.supervisor_heartbeat_s = self.t_s
        hb = self.supervisor_heartbeat_s
        self.loop.tick(self.t_s, None if hb is None else self.t_s - hb)
        self.cycles += 1

    def fork(self) -> LocalRound:
        """An independent copy of both machines at this instant, on a CAN channel of its own:
        the controller (sequencer, monitor, PIDs, what it last heard) and the simulated rig
        (physics, truth, noise generator). The rig model, the rock face and the boom geometry
        are immutable and shared. Used to run a fault and its healthy twin from one state."""
        self.node.receive()  # the commands in flight reach this rig now, as at its next step
        new = copy.copy(self)
        shared: dict[int, Any] = {
            id(self.rig): self.rig,
            id(self.sim.face): self.sim.face,
            id(self.sim.boom): self.sim.boom,
            id(self.sim.p): self.sim.p,
        }
        new.channel = f"jumbo-{uuid.uuid4().hex[:8]}"
        new._sim_bus = open_bus("virtual", new.channel)
        new.sim = copy.deepcopy(self.sim, shared)
        new.node = self.node.rebound(new.sim, new._sim_bus)
        new.port = CanPort(CanConfig("virtual", new.channel))
        new.loop = self.loop.copy_on(new.port, copy.deepcopy(self.loop.seq, shared))
        return new

    def run_for(self, seconds: float) -> None:
        for _ in range(round(seconds / self.dt)):
            self.step()

    def start(self, round_id: str = "round-1", holes: list[HoleTarget] | None = None) -> None:
        """The plan's holes (given the face scan's rock when there is one), or ``holes``."""
        plan = self.plan.holes
        axes = [(h.id, h.collar, h.toe) for h in plan]
        scanned = scan_fields(load_scan(self.scan_file), axes) if self.scan_file else {}
        held = tolerance_fields(
            [h.type for h in plan], [self.registration_sigma_m.get(h.id) for h in plan]
        )
        planned = [  # as a console's start sends them, through the message's own checks
            HoleTarget.of(
                wire.HoleIn.model_validate(
                    {"id": h.id, "collar": h.collar, "toe": h.toe, **scanned.get(h.id, {}), **tol}
                )
            )
            for h, tol in zip(plan, held, strict=True)
        ]
        holes = planned if holes is None else holes
        # priced as the node prices a start off its loop: every move round the face as planned
        self.loop.seq.start(round_id, holes, self.loop.seq.price_round(holes))

    def close(self) -> None:
        self.port.close()
        self._sim_bus.shutdown()

    def run(
        self,
        speed: float = 0.0,
        max_sim_s: float | None = None,
        progress: Callable[[LocalRound], None] | None = None,
        progress_every_s: float = 1.0,
        watcher: Watcher | None = None,
        holes: list[HoleTarget] | None = None,
    ) -> RoundResult:
        """The whole round (the plan's holes, or ``holes``); with a ``watcher`` (a fault
        injection), until it has seen enough."""
        events: list[dict[str, Any]] = []
        wall0 = time.perf_counter()
        self.run_for(WARM_UP_S)
        self.start(holes=holes)
        limit = max_sim_s or 400.0 * len(self.plan.holes) + 120.0
        cycle_wall: list[float] = []
        next_progress = self.t_s
        status = "timeout"
        first = self.plan.holes[0].id
        while self.t_s < limit:
            if watcher is not None and not watcher.started and watcher.due(self, first):
                watcher.start(self)
            c0 = time.perf_counter()
            self.step()
            cycle_wall.append(time.perf_counter() - c0)
            events += [e.record() for e in self.loop.drain_events()]
            phase = self.loop.seq.phase
            watching = watcher is not None and watcher.started
            if watching:
                assert watcher is not None
                watcher.after_step(self)
                if not watcher.done:
                    continue
            if phase in (Phase.DONE, Phase.ABORTED, Phase.FAULT, Phase.ESTOP) or watching:
                status = {Phase.DONE: "done", Phase.ABORTED: "aborted"}.get(
                    phase, f"{phase.name.lower()}: {self.loop.seq.fault_reason}"
                )
                if phase in ACTIVE:
                    status = f"running ({phase.name}) when the fault's watch ended"
                break
            if progress and self.t_s >= next_progress:
                progress(self)
                next_progress = self.t_s + progress_every_s
            if speed > 0:
                lag = wall0 + self.t_s / speed - time.perf_counter()
                if lag > 0:
                    time.sleep(lag)
        self.sim.finish_hole()
        seq = self.loop.seq
        assert self.params is not None
        survey = as_drilled(
            self.sim.drilled,
            [h.id for h in self.plan.holes],
            self.plan.collars_m(),
            self.params.survey.noise_sigma_m,
            self.seed,
        )
        return RoundResult(
            status,
            list(seq.drilled),
            list(seq.skipped),
            events,
            survey,
            self.t_s,
            time.perf_counter() - wall0,
            self.cycles,
            cycle_wall,
        )
