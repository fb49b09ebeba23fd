"""No command sequence wedges the rig: a Hypothesis state machine over the sequencer and the
controller's command handling together, on the simulated rig.

Rules: start, pause, resume, abort, e-stop, reset, machine faults (its e-stop button, manual,
a silent bus), lost supervision, ticks of any length, and a restart from the journal. After every
step the invariant forks the whole rig and shows the way out: the operator fixes the machine,
aborts the open round, resets, and a new round starts and moves.
"""

from __future__ import annotations

import copy
import itertools
from dataclasses import replace
from pathlib import Path
from shutil import rmtree
from tempfile import TemporaryDirectory, mkdtemp
from typing import Any

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from controller import wire
from controller.commands import CommandHandler
from controller.journal import JOURNALED, Journal
from controller.reach import check_holes
from controller.rig_model import load_rig
from controller.sequencer import (
    ACTIVE,
    STOPPED,
    Feedback,
    Outputs,
    Phase,
    Sequencer,
)
from controller.wire import Reply
from sim.boom import load_boom
from sim.face import build_face
from sim.params import load_params
from sim.rig import SimRig
from tests.conftest import short_plan

RIG = load_rig()
PLAN = short_plan(2)
HOLES = [
    wire.HoleIn(id=h.id, collar=tuple(h.collar), toe=tuple(h.toe))  # type: ignore[arg-type]
    for h in PLAN.holes
]
_ids = itertools.count(1)


class Rig:
    """The controller (sequencer + command handler + journal) and the simulated machine, coupled
    directly (the CAN link is tested elsewhere; here it would only cost time): each cycle the
    machine steps and reports, the sequencer ticks, the valves go back to the machine."""

    def __init__(self, journal: Path) -> None:
        params = load_params().in_rock(0.4)  # soft: a few seconds of run_on collar and drill
        collars, toes = PLAN.collars_m(), PLAN.toes_m()
        [reach] = check_holes(RIG, ["1"], collars[:1], toes[:1])
        q0 = np.array([*(np.array(reach.joints) - 0.01), 0.0])  # parked near the first hole
        self.sim = SimRig(
            load_boom(params.deflection),
            build_face(collars, toes, "smooth", params.face, 5),
            params,
            seed=5,
            q0=q0,
        )
        self.seq = Sequencer(RIG)
        self.commands = CommandHandler(self.seq, "r1")
        self.journal_path = journal
        self.journal = Journal(journal)
        self.t_s = 0.0
        self.heartbeat_s: float | None = 0.0
        self.supervisor_silent = False
        self.out = Outputs()
        self.phase_at_tick = Phase.IDLE
        self._fb: Feedback | None = None
        self._rx_s = -1e9
        self._alive = 0
        self.tick(20)

    def feedback(self) -> Feedback:
        assert self._fb is not None
        fresh = self.t_s - self._rx_s <= RIG.control.feedback_timeout_s
        return replace(self._fb, fresh=fresh, stale_reason="" if fresh else "no feedback")

    def command(self, verb: str, msg: wire.Msg) -> Reply:
        age = None if self.heartbeat_s is None else self.t_s - self.heartbeat_s
        return self.commands.handle(verb, msg, self.feedback(), age)

    def tick(self, cycles: int) -> None:
        dt = 1.0 / RIG.control.rate_hz
        for _ in range(cycles):
            self.t_s += dt
            self.sim.step(dt)
            s = self.sim.sensors()
            if not self.sim.faults.silent:
                self._rx_s = self.t_s
                self._fb = Feedback(
                    q=s.q[:6],
                    q7_m=float(s.q[6]),
                    rock_drill_m=s.rock_drill_m,
                    feed_pressure_bar=s.feed_pressure_bar,
                    contact=s.contact,
                    estop=s.estop,
                    auto_mode=s.auto_mode,
                    hydraulics_on=s.hydraulics_on,
                    fresh=True,
                    sample_t_s=self.t_s,
                )
            if not self.supervisor_silent:
                self.heartbeat_s = self.t_s
            age = None if self.heartbeat_s is None else self.t_s - self.heartbeat_s
            self.out = self.seq.tick(self.t_s, self.feedback(), age)
            self.phase_at_tick = self.seq.phase
            if self.out.send_valves:
                self.sim.set_valves(np.array(self.out.valves, dtype=np.float64))
                self.sim.set_drill(self.out.percussion, self.out.rotation, self.out.flushing)
            self._alive = (self._alive + 1) % 256
            self.sim.controller_alive(self._alive, self.out.motion_enable)
            for ev in self.seq.events:
                if ev.kind in JOURNALED:
                    self.journal.append(ev.record())
            self.seq.events.clear()

    def restart(self) -> None:
        """The controller process killed and started again: only its journal survives. A
        process takes longer to start than the machine's watchdog (0.3 s) to lock the boom."""
        dt = 1.0 / RIG.control.rate_hz
        for _ in range(50):  # 0.5 s with no controller: no heartbeat, the valves as they were
            self.t_s += dt
            self.sim.step(dt)
        self.journal.close()
        self.journal = Journal(self.journal_path)
        st = Journal.replay(self.journal_path)
        self.seq = Sequencer(RIG)
        if st.active:
            self.seq.restore_journal(st)  # as the controller's node does
        self.commands = CommandHandler(self.seq, "r1")
        self.out = Outputs()  # a new process has sent nothing yet
        self.phase_at_tick = self.seq.phase

    def fork(self) -> Rig:
        shared: dict[int, Any] = {
            id(RIG): RIG,
            id(self.sim.face): self.sim.face,
            id(self.sim.boom): self.sim.boom,
            id(self.sim.p): self.sim.p,
            id(self.journal): None,
        }
        other = copy.deepcopy(self, shared)
        other.journal_path = Path(mkdtemp(prefix="fork-", dir=_TMP.name)) / "journal"
        other.journal_path.write_bytes(self.journal_path.read_bytes())
        other.journal = Journal(other.journal_path)
        return other

    def close(self) -> None:
        """Its journal closed and its folder gone (a fork per Hypothesis step: thousands)."""
        self.journal.close()
        rmtree(self.journal_path.parent, ignore_errors=True)


def _way_out(rig: Rig) -> None:
    """From any state: heal the machine, abort, reset, start a new round (once the boom has come
    to rest from the stop, within a second); it must move."""
    f = rig.sim.faults
    f.estop = f.manual = f.silent = False
    rig.supervisor_silent = False
    rig.tick(3)  # fresh feedback and heartbeat again
    if rig.seq.round_id is not None:
        assert rig.command("abort", wire.RoundCmd(round_id=rig.seq.round_id)).ok
    reset = rig.command("reset", wire.ResetCmd())
    assert reset.ok, reset.reason
    assert rig.seq.phase in (Phase.IDLE, Phase.DONE, Phase.ABORTED), rig.seq.phase
    new_id = f"way-out-{next(_ids)}"
    reply = rig.command("start", wire.StartCmd(round_id=new_id, holes=tuple(HOLES)))
    for _ in range(100):  # a boom still coasting from the stop: refused until it rests (1 s)
        if reply.ok or reply.code != wire.COASTING:
            break
        rig.tick(1)
        reply = rig.command("start", wire.StartCmd(round_id=new_id, holes=tuple(HOLES)))
    assert reply.ok, f"start refused from {rig.seq.phase.name}: {reply.reason}"
    rig.tick(5)
    assert rig.seq.phase in ACTIVE and rig.seq.round_id == new_id, (
        f"{rig.seq.phase.name}: {rig.seq.fault_reason}"
    )


_PROTOTYPE: list[Rig] = []
_TMP = TemporaryDirectory(prefix="jumbo-states-")
"""Every journal of this module's rigs, removed with it when the process ends."""


def _new_rig() -> Rig:
    """A fresh rig per example: a fork of one built once (the rock face takes a while)."""
    if not _PROTOTYPE:
        _PROTOTYPE.append(Rig(Path(mkdtemp(prefix="prototype-", dir=_TMP.name)) / "journal"))
    return _PROTOTYPE[0].fork()


class CommandStates(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.rig = _new_rig()
        self.round_id: str | None = None

    def teardown(self) -> None:
        self.rig.close()

    @rule()
    def start(self) -> None:
        rid = f"r-{next(_ids)}"
        reply = self.rig.command("start", wire.StartCmd(round_id=rid, holes=tuple(HOLES)))
        if reply.ok:
            self.round_id = rid
        else:  # a refusal changes nothing and says why
            assert reply.reason

    @rule(verb=st.sampled_from(["pause", "resume", "abort"]))
    def round_command(self, verb: str) -> None:
        rid = self.rig.seq.round_id or self.round_id or "none"
        before = self.rig.seq.phase
        reply = self.rig.command(verb, wire.RoundCmd(round_id=rid))
        if verb == "abort" and reply.ok and before != Phase.ESTOP:
            assert self.rig.seq.phase not in ACTIVE | STOPPED
        if verb == "resume" and before == Phase.ESTOP:
            assert not reply.ok  # only a reset clears an e-stop

    @rule()
    def estop(self) -> None:
        assert self.rig.command("estop", wire.EstopCmd()).ok
        self.rig.tick(1)
        assert self.rig.seq.phase == Phase.ESTOP
        assert self.rig.out.valves == [0] * 8

    @rule()
    def reset(self) -> None:
        before = self.rig.seq.phase
        reply = self.rig.command("reset", wire.ResetCmd())
        if reply.ok and before in (Phase.ESTOP, Phase.FAULT):
            assert self.rig.seq.phase in (Phase.IDLE, Phase.PAUSED, Phase.DONE, Phase.ABORTED)
            self.rig.tick(1)  # a reset moves nothing
            assert not self.rig.out.motion_enable

    @rule(switch=st.sampled_from(["estop", "manual", "silent", "supervision"]), on=st.booleans())
    def machine(self, switch: str, on: bool) -> None:
        if switch == "supervision":
            self.rig.supervisor_silent = on
        else:
            setattr(self.rig.sim.faults, switch, on)

    @rule(cycles=st.integers(1, 60))
    def tick(self, cycles: int) -> None:
        self.rig.tick(cycles)

    @precondition(lambda self: self.rig.seq.phase in ACTIVE)
    @rule(seconds=st.floats(0.5, 6.0))
    def run_on(self, seconds: float) -> None:
        self.rig.tick(round(seconds * 100))

    @rule()
    def restart(self) -> None:
        self.rig.restart()
        assert self.rig.seq.phase in (Phase.IDLE, Phase.PAUSED)

    @invariant()
    def a_new_round_can_always_start(self) -> None:
        other = self.rig.fork()
        try:
            _way_out(other)
        finally:
            other.close()

    @invariant()
    def stopped_means_no_motion(self) -> None:
        # judged on the last cycle's phase: a command (abort) takes effect at the next cycle
        out = self.rig.out
        if self.rig.phase_at_tick not in ACTIVE:
            assert out.valves == [0] * 8 and not out.motion_enable


CommandStates.TestCase.settings = settings(stateful_step_count=10)  # examples: the profile's
test_no_command_sequence_wedges_the_rig = CommandStates.TestCase


def test_a_start_right_after_an_abort_mid_move_waits_for_the_boom_to_rest() -> None:
    """Hypothesis found it: a round aborted while its boom moved fast, reset and started again
    in the same instant, held the boom where it then was, and the boom, still coasting, left
    that hold's envelope (1.9 cm against 1.6): FAULT. The start is now refused, saying why,
    until the boom has come to rest; then it is taken and the boom moves."""
    rig = Rig(Path(mkdtemp(prefix="rest-", dir=_TMP.name)) / "journal")
    try:
        rig.tick(3)
        assert rig.command("start", wire.StartCmd(round_id="a", holes=tuple(HOLES))).ok
        while not (rig.seq.phase == Phase.MOVE and rig.seq.monitor.boom_speed() > 0.05):
            rig.tick(1)
            assert rig.t_s < 60.0, rig.seq.phase
        assert rig.command("abort", wire.RoundCmd(round_id="a")).ok
        assert rig.command("reset", wire.ResetCmd()).ok
        early = rig.command("start", wire.StartCmd(round_id="b", holes=tuple(HOLES)))
        assert not early.ok and "still coming to rest" in early.reason
        assert early.code == wire.COASTING
        rig.tick(1)  # the abort takes effect: valves closed, the boom coasts to a stop
        for _ in range(100):
            if rig.seq.monitor.boom_speed() <= 0.005:
                break
            rig.tick(1)
        later = rig.command("start", wire.StartCmd(round_id="b", holes=tuple(HOLES)))
        assert later.ok, later.reason
        rig.tick(5)
        assert rig.seq.phase in ACTIVE and rig.seq.round_id == "b", rig.seq.fault_reason
    finally:
        rig.close()
