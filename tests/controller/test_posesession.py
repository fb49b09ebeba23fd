"""The controller's own calibration session (``cmd/calibrate``, ``cmd/pose_measured``): every
command that moves the boom is checked by the controller itself (signature, the machine ready,
supervised, no round open, no e-stop latched, each pose inside the limits and clear of the rock),
and every stop (the e-stop command, the machine's e-stop, lost CAN feedback, lost supervision)
puts every valve to 0 in the cycle it is seen. Driven in simulated time against the simulated
machine on a virtual CAN channel, as ``survey_in_process`` drives it."""

from __future__ import annotations

import functools
import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from controller import wire
from controller.approval import Verifier, poses_digest, sign
from controller.can.bus import CanConfig, CanPort
from controller.commands import CommandHandler
from controller.control_loop import ControlLoop
from controller.plans import load_plan
from controller.posesession import PoseSession
from controller.rig_model import load_rig
from controller.sequencer import Phase
from controller.sequencer.safety import AT_REST
from jumbo.calibrate import designed_poses
from sim.boom import load_boom
from sim.canio import SimCanNode, open_bus
from sim.face import build_face
from sim.params import load_params
from sim.rig import SimRig
from tests.conftest import PLANS, ready_feedback

RIG = load_rig()
PLAN = load_plan(PLANS / "traelen.json")
FACE = [{"id": h.id, "collar": h.collar, "toe": h.toe} for h in PLAN.holes]
POSES = [[float(v) for v in q] for q in designed_poses(RIG, PLAN, 24, 1)[0][:2]]
KEY = b"k" * 32
NOW = 1_800_000_000.0


def _signed(verb: str, session: str, digest: str, key: bytes = KEY) -> str:
    return sign(key, verb, "r1", session, "test", NOW, digest)


def _calibrate(
    poses: list[list[float]] = POSES, session: str = "cal-1", **kw: object
) -> wire.CalibrateCmd:
    doc: dict[str, object] = {
        "session_id": session,
        "poses": poses,
        "face": FACE,
        "approval": _signed("calibrate", session, poses_digest(poses, FACE)),
    }
    return wire.CalibrateCmd.model_validate(doc | kw)


def _session() -> PoseSession:
    return PoseSession(RIG, "r1", Verifier(KEY), clock=lambda: NOW)


def _accept(
    s: PoseSession, msg: wire.CalibrateCmd, age: float | None = 0.0, **kw: object
) -> wire.Reply:
    args: dict[str, object] = dict(
        fb=ready_feedback(),
        supervision_age_s=age,
        estop_latched=False,
        round_open=False,
        boom_speed=0.0,
    )
    return s.calibrate(msg, **(args | kw))  # type: ignore[arg-type]


def test_a_calibration_is_refused_unsigned_forged_replayed_or_for_other_poses() -> None:
    s = _session()
    unsigned = _calibrate(approval=None)
    assert _accept(s, unsigned).reason == "calibrate refused: no signed approval from the server"
    forged = _calibrate(
        approval=_signed("calibrate", "cal-1", poses_digest(POSES, FACE), b"x" * 32)
    )
    assert "signature is wrong" in _accept(s, forged).reason
    other = _calibrate(approval=_signed("calibrate", "cal-1", poses_digest(POSES[:1], FACE)))
    assert _accept(s, other).reason == "calibrate refused: the approval is for another holes"
    good = _calibrate()
    assert _accept(s, good).ok and s.active
    s.stop("test")
    s.tick(0.0, ready_feedback(), 0.0)
    assert not s.active
    assert "a replay" in _accept(s, good).reason
    assert not s.active


@pytest.mark.parametrize(
    ("kw", "why"),
    [
        ({"estop_latched": True}, "the e-stop is latched: reset it first"),
        (
            {"fb": ready_feedback(q7_m=0.8)},
            "the feed is out (feeder telescope 0.80 m, rock drill 0.00 m; at most 0.01 m): "
            "retract it first",
        ),
        (
            {"fb": ready_feedback(rock_drill_m=0.3)},
            "the feed is out (feeder telescope 0.00 m, rock drill 0.30 m; at most 0.01 m): "
            "retract it first",
        ),
        ({"round_open": True}, "a round is open on this rig; abort it first"),
        ({"age": None}, "no supervision: the server's heartbeat was never seen"),
        ({"age": 0.9}, "no supervision: the server's heartbeat is 0.9 s old (limit 0.5 s)"),
        ({"fb": ready_feedback(estop=True)}, "the machine's e-stop button is pressed"),
        ({"fb": ready_feedback(auto_mode=False)}, "the machine is in manual"),
        ({"boom_speed": 0.05}, "the boom is still coming to rest; try again"),
    ],
)
def test_a_calibration_is_refused_unless_the_rig_is_free_ready_and_supervised(
    kw: dict[str, object], why: str
) -> None:
    s = _session()
    reply = _accept(s, _calibrate(), **kw)
    assert not reply.ok and reply.reason == why and not s.active


def test_a_pose_outside_the_limits_or_near_the_rock_is_refused_naming_it() -> None:
    s = _session()
    wild = [POSES[0], [9.0, 0.0, 0.0, 0.0, 0.0, 0.0]]
    assert _accept(s, _calibrate(wild)).reason == "pose 2: outside the joints' limits"
    from controller.reach import check_holes

    collar, toe = PLAN.collars_m()[:1], PLAN.toes_m()[:1]
    into = 0.5 * (toe - collar) / np.linalg.norm(toe - collar)
    [r] = check_holes(RIG, ["1"], collar + into, toe + into)
    at_rock = [float(v) for v in r.joints]  # the feed's standoff half a metre into the rock
    reply = _accept(s, _calibrate([POSES[0], at_rock]))
    assert reply.reason.startswith("pose 2: the feed comes") and "from the rock" in reply.reason
    assert not s.active


def test_a_second_calibration_start_and_an_early_pose_measured_are_refused() -> None:
    s = _session()
    assert _accept(s, _calibrate()).ok
    again = _accept(s, _calibrate(session="cal-2"))
    assert again.reason == "calibration cal-1 is running; abort it first"
    early = wire.PoseMeasuredCmd(
        session_id="cal-1", index=0, approval=_signed("pose_measured", "cal-1", "0")
    )
    assert s.measured(early, ready_feedback(), 0.0).reason == "pose 1 is not the pose held"
    unsigned = wire.PoseMeasuredCmd(session_id="cal-1", index=0)
    assert "no signed approval" in s.measured(unsigned, ready_feedback(), 0.0).reason
    other = wire.PoseMeasuredCmd(
        session_id="cal-9", index=0, approval=_signed("pose_measured", "cal-9", "0")
    )
    assert s.measured(other, ready_feedback(), 0.0).reason == "no calibration 'cal-9' is running"


@dataclass
class Bench:
    sim: SimRig
    node: SimCanNode
    loop: ControlLoop
    session: PoseSession
    t: float = 0.0
    age: float | None = 0.0

    def __post_init__(self) -> None:
        self.rounds = CommandHandler(self.loop.seq, "r1")  # the round's, as the node has one

    def cycle(self, step_machine: bool = True) -> wire.Reply | None:
        dt = 1.0 / RIG.control.rate_hz
        self.t += dt
        if step_machine:
            self.node.step(dt)
        if self.session.active:
            seq = self.loop.seq
            out = self.loop.exchange(
                self.t, lambda fb: self.session.tick_with(seq, self.t, fb, self.age)
            )
        else:
            out = self.loop.tick(self.t, self.age)
        self.out = out
        return None

    def command(self, verb: str, msg: wire.Msg) -> wire.Reply:
        """As the controller's node answers one, between two cycles."""
        fb = self.loop.feedback(self.t)
        reply = self.session.route(verb, msg, fb, self.age, self.loop.seq)
        if reply is None:
            reply = self.rounds.handle(verb, msg, fb, self.age)
        return reply

    def until(self, cond, limit_s: float = 120.0) -> None:  # type: ignore[no-untyped-def]
        for _ in range(round(limit_s * RIG.control.rate_hz)):
            if cond():
                return
            self.cycle()
        raise AssertionError("timed out")

    def moving(self) -> bool:
        return self.session.active and any(self.out.valves[:6])

    def ended(self) -> wire.CalibrationEnded:
        [ev] = [e.data for e in self.session.events if e.kind == wire.EventKind.CALIBRATION_ENDED]
        assert isinstance(ev, wire.CalibrationEnded)
        return ev


@pytest.fixture
def bench() -> Iterator[Bench]:
    params = load_params()
    boom = load_boom(params.deflection, true_rig=params.true_rig, true_rig_seed=1)
    rock = build_face(PLAN.collars_m(), PLAN.toes_m(), "smooth", params.face, 1)
    sim = SimRig(boom, rock, params, seed=1)
    channel = f"posesession-{uuid.uuid4().hex[:8]}"
    bus = open_bus("virtual", channel)
    port = CanPort(CanConfig("virtual", channel))
    try:
        loop = ControlLoop(RIG, port)
        b = Bench(sim, SimCanNode(sim, bus), loop, _session())
        for _ in range(20):  # the machine's frames seen: fresh feedback
            b.cycle()
        fb = loop.feedback(b.t)
        assert _accept(b.session, _calibrate(), fb=fb).ok
        b.cycle()
        b.until(b.moving, 10.0)
        yield b
    finally:
        port.close()
        bus.shutdown()


def _all_stopped(b: Bench) -> None:
    assert b.out.valves == [0] * 8 and not b.out.motion_enable
    assert not b.session.active


def _held(b: Bench, i: int) -> wire.PoseHeld | None:
    for e in b.session.events:
        if isinstance(e.data, wire.PoseHeld) and e.data.index == i:
            return e.data
    return None


def test_the_poses_are_held_announced_and_measured_in_turn_to_the_end(bench: Bench) -> None:
    b = bench
    for i in range(len(POSES)):
        b.until(functools.partial(_held, b, i))
        held = _held(b, i)
        assert held is not None and np.allclose(held.readings, POSES[i], atol=2e-3)
        for _ in range(50):  # held until measured: it does not go on by itself
            b.cycle()
        assert b.session.index == i  # and held there
        assert np.allclose(b.loop.feedback(b.t).q, POSES[i], atol=2e-3)
        msg = wire.PoseMeasuredCmd(
            session_id="cal-1", index=i, approval=_signed("pose_measured", "cal-1", str(i))
        )
        assert b.session.measured(msg, b.loop.feedback(b.t), 0.0).ok
    b.cycle()
    assert b.ended().status == "done" and not b.session.active


def test_the_e_stop_command_stops_every_valve_in_the_cycle_it_is_taken(bench: Bench) -> None:
    b = bench
    assert b.command("estop", wire.EstopCmd(reason="operator")).ok
    b.cycle()
    _all_stopped(b)
    assert b.ended().status == "stopped" and b.ended().reason == "e-stop: operator"
    assert not b.session.ended_by_estop  # the operator's: the round's handler latched it
    assert b.loop.seq.estop_latched
    b.cycle()
    assert b.loop.seq.phase == Phase.ESTOP
    # a calibration is refused until the reset, and so is one taken in the e-stop's own cycle
    again = _calibrate(session="cal-2")
    assert b.command("calibrate", again).reason == "the e-stop is latched: reset it first"


def test_a_calibrate_taken_in_the_cycle_after_an_e_stop_is_refused(bench: Bench) -> None:
    b = bench
    b.command("abort", wire.RoundCmd(round_id="cal-1"))
    b.cycle()
    b.until(lambda: b.loop.seq.monitor.boom_speed() <= AT_REST, 10.0)
    assert b.command("estop", wire.EstopCmd(reason="operator")).ok  # no tick between
    reply = b.command("calibrate", _calibrate(session="cal-2"))
    assert reply.reason == "the e-stop is latched: reset it first" and not b.session.active


def test_any_pause_or_abort_ends_a_calibration_and_a_start_is_refused_meanwhile(
    bench: Bench,
) -> None:
    b = bench
    start = wire.StartCmd(round_id="R1", holes=(wire.HoleIn(**FACE[0]),))
    assert b.command("start", start).reason == "calibration cal-1 is running; abort it first"
    assert b.command("resume", wire.RoundCmd(round_id="R0")).reason.startswith("calibration cal-1")
    assert b.command("pause", wire.RoundCmd(round_id="R0")).ok  # names another round
    b.cycle()
    _all_stopped(b)
    assert b.ended().reason == "paused by the supervisor"


def test_after_a_stop_mid_move_the_rounds_monitor_knows_the_boom_still_coasts(
    bench: Bench,
) -> None:
    """A start's "at rest" is judged by the sequencer's monitor: it saw the calibration's moves
    (else it would judge by samples from before it, a boom at rest)."""
    b = bench
    for _ in range(100):  # well under way
        b.cycle()
    b.command("abort", wire.RoundCmd(round_id="cal-1"))
    b.cycle()
    _all_stopped(b)
    assert b.loop.seq.monitor.boom_speed() > AT_REST
    start = wire.StartCmd(round_id="R1", holes=(wire.HoleIn(**FACE[0]),))
    reply = b.command("start", start)
    assert not reply.ok and reply.code == wire.COASTING, reply


def test_the_machines_e_stop_stops_every_valve_in_the_cycle_it_is_seen(bench: Bench) -> None:
    b = bench
    b.sim.faults.estop = True
    for _ in range(20):
        b.cycle()
        if b.loop.feedback(b.t).estop:  # the cycle that saw it
            break
    _all_stopped(b)
    assert b.ended().reason.endswith("machine e-stop") and b.session.ended_by_estop
    b.sim.faults.estop = False  # released at once: the stop stays latched until a reset
    for _ in range(20):
        b.cycle()
    assert b.loop.seq.phase == Phase.ESTOP
    assert b.command("reset", wire.ResetCmd()).ok and b.loop.seq.phase == Phase.IDLE


def test_lost_supervision_stops_every_valve_in_the_cycle_it_is_seen(bench: Bench) -> None:
    b = bench
    b.age = RIG.safety.supervision_timeout_s + 0.01
    b.cycle()
    _all_stopped(b)
    assert "lost supervision" in b.ended().reason and not b.session.ended_by_estop


def test_lost_can_feedback_stops_every_valve_in_the_cycle_it_is_seen(bench: Bench) -> None:
    b = bench
    limit = RIG.control.feedback_timeout_s + RIG.safety.link_jitter_s
    t_cut = b.t
    while b.session.active:
        b.cycle(step_machine=False)  # the cable cut: no frame comes
        assert b.t - t_cut < limit + 0.02
        if b.session.active:
            assert any(b.out.valves[:6])  # not stopped before it is seen
    _all_stopped(b)
    assert "lost CAN feedback" in b.ended().reason


def test_a_held_pose_that_drifts_is_stopped_within_the_hold_envelope(bench: Bench) -> None:
    """Held, the boom must stay where it held its readings, as a round's holds are judged:
    a valve stuck open on the boom lift stops it at the hold envelope (1.5 cm + the link's
    jitter), not at the moving boom's 8 cm (it stopped at 3.5 cm, by the rate check)."""
    b = bench
    b.until(functools.partial(_held, b, 0))
    held = _held(b, 0)
    assert held is not None
    front = RIG.feeder_front_m(np.array(held.readings), 0.0)
    b.sim.faults.stuck_valves = {1: 900.0}  # 9 % of the stroke, the boom lift's
    b.until(lambda: not b.session.active, 5.0)
    _all_stopped(b)
    assert "from the held pose" in b.ended().reason
    moved = float(np.linalg.norm(RIG.feeder_front_m(b.loop.feedback(b.t).q, 0.0) - front))
    limit = RIG.safety.hold_envelope_m + RIG.safety.link_jitter_s * RIG.safety.jitter_envelope_m_s
    assert moved < limit + 0.005, moved
