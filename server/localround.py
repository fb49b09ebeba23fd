"""A whole round in one process: the simulated rig and the controller on one python-can bus.

This is the composition root of ``jumbo round`` (issue 4): it is the one place outside ``sim/``
that imports the simulator, and it wires the two together only through CAN frames on a python-can
``virtual`` channel, exactly as separate processes would. Time is simulated: each cycle steps the
rig's physics by ``dt`` and then ticks the controller at the same simulated time; ``speed`` > 0
paces the loop at that multiple of real time, 0 runs as fast as it can.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from controller.can.bus import CanConfig, CanPort
from controller.model import RigModel
from controller.plans import Plan
from controller.runtime import ControlLoop
from controller.sequencer import Phase, Sequencer
from sim.boom import load_boom
from sim.canio import SimCanNode
from sim.face import FaceKind, build_face
from sim.params import SimParams, load_params
from sim.rig import SimRig
from sim.survey import as_drilled

WARM_UP_S = 0.2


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

    def __post_init__(self) -> None:
        if self.plan.frame != "rig":
            raise ValueError("LocalRound needs the plan in the rig frame (register it first)")
        self.params = self.params or load_params()
        self.channel = channel = f"jumbo-{uuid.uuid4().hex[:8]}"
        self._sim_bus = can.Bus(interface="virtual", channel=channel)
        boom = load_boom(self.params.deflection)
        rock = build_face(
            self.plan.collars_m(), self.plan.toes_m(), self.face, self.params.face, self.seed
        )
        self.sim = SimRig(boom, rock, self.params, seed=self.seed)
        self.node = SimCanNode(self.sim, self._sim_bus)
        self.port = CanPort(CanConfig("virtual", channel))
        self.loop = ControlLoop(self.rig, self.port, Sequencer(self.rig))
        self.dt = 1.0 / self.rig.control.rate_hz
        self.t_s = 0.0
        self.cycles = 0

    def step(self) -> None:
        self.t_s += self.dt
        self.node.step(self.dt)
        self.loop.tick(self.t_s)
        self.cycles += 1

    def run_for(self, seconds: float) -> None:
        for _ in range(round(seconds / self.dt)):
            self.step()

    def start(self, round_id: str = "round-1") -> None:
        from controller.sequencer import HoleTarget

        holes = [HoleTarget(h.id, h.collar, h.toe) for h in self.plan.holes]
        self.loop.seq.start(round_id, holes)

    def close(self) -> None:
        self.port.close()
        self._sim_bus.shutdown()

    def run(
        self,
        speed: float = 0.0,
        max_sim_s: float | None = None,
        progress: Callable[[LocalRound], None] | None = None,
        progress_every_s: float = 1.0,
    ) -> RoundResult:
        events: list[dict[str, Any]] = []
        wall0 = time.perf_counter()
        self.run_for(WARM_UP_S)
        self.start()
        limit = max_sim_s or 400.0 * len(self.plan.holes) + 120.0
        cycle_wall: list[float] = []
        next_progress = self.t_s
        status = "timeout"
        while self.t_s < limit:
            c0 = time.perf_counter()
            self.step()
            cycle_wall.append(time.perf_counter() - c0)
            events += self.loop.drain_events()
            phase = self.loop.seq.phase
            if phase in (Phase.DONE, Phase.ABORTED, Phase.FAULT, Phase.ESTOP):
                status = {Phase.DONE: "done", Phase.ABORTED: "aborted"}.get(
                    phase, f"{phase.name.lower()}: {self.loop.seq.fault_reason}"
                )
                break
            if progress and self.t_s >= next_progress:
                progress(self)
                next_progress = self.t_s + progress_every_s
            if speed > 0:
                lag = wall0 + self.t_s / speed - time.perf_counter()
                if lag > 0:
                    time.sleep(lag)
        self.sim._finish_hole()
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


def measured_collars(events: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """The rig's own collar measurement per hole (FK at contact), from the events."""
    return {e["hole"]: np.array(e["collar_rig_m"]) for e in events if e["kind"] == "hole_collared"}
