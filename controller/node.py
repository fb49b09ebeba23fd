"""``jumbo controller``: one rig's controller as a process — CAN to the machine, Zenoh to the server.

Each cycle (100 Hz of real time, or ``time_scale`` × faster in simulated time): take the commands
the Zenoh callbacks queued and answer them, check supervision, tick the control loop, append the
cycle's events to the journal and only then publish them, and publish the state at 20 Hz.

Supervision: the supervising client (the server, or ``jumbo round``) must send a heartbeat at
least every ``[safety] supervision_timeout_s`` of the rig file (0.5 s: a radio remote's receiver
goes to e-stop after ~450 ms without its link). Start and resume are refused without a fresh one
(:mod:`controller.commands`); silence during a round → the safety monitor pauses it (every
valve 0) and it resumes only on an explicit resume.

A calibration's pose program (``cmd/calibrate``, :mod:`controller.posesession`) is ticked
instead of the sequencer while it runs, behind the same safety monitor; the e-stop ends it in
the cycle it is taken and latches as in a round.

Start is idempotent by round id: repeating it (a lost reply) answers "already started" and does
not start a second round. Killed and started again, the controller replays its journal, comes
back paused with the finished holes reported, and never drills them again.
"""

from __future__ import annotations

import functools
import json
import sys
import threading
import time
import uuid
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller import wire
from controller.approval import Verifier, load_key
from controller.can.bus import CanConfig, CanPort
from controller.commandline import SignalStop, stop_on_signals
from controller.commands import CommandHandler
from controller.control_loop import ControlLoop
from controller.journal import JOURNALED, Journal
from controller.kinematics.ik import NOGIL_BATCH
from controller.link import Command, RigLink, ZenohConfig
from controller.posesession import CALIBRATING, PoseSession
from controller.reach import check_holes, feed_reserve_m
from controller.rig_model import RigModel, load_rig
from controller.rt_priority import enter_realtime
from controller.sequencer import STOPPED, Feedback, Outputs, Sequencer
from controller.urdf import to_urdf
from controller.wire import EventKind

STATE_PERIOD_S = 0.05


LOGGED = frozenset(
    {
        EventKind.FAULT,
        EventKind.ESTOP,
        EventKind.PAUSED,
        EventKind.SUPERVISION_LOST,
        EventKind.CALIBRATION_ENDED,
    }
)


@dataclass(frozen=True)
class NodeConfig:
    rig_id: str = "r1"
    can: CanConfig = field(default_factory=CanConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    journal: Path = Path("var/controller.journal")
    supervision_timeout_s: float | None = None
    """Instead of the rig file's ``[safety] supervision_timeout_s``."""
    time_scale: float = 1.0
    rig_file: str | None = None
    rt_priority: int = 0
    """SCHED_FIFO priority of the loop's thread once started (0 = normal; ``jumbo controller``: 50)."""
    feedback_timeout_s: float | None = None
    """Instead of the rig file's ``[control] feedback_timeout_s`` (for a simulated link only)."""
    link_jitter_s: float | None = None
    """Instead of the rig file's ``[safety] link_jitter_s`` (for a simulated link only)."""
    follow_persist_s: float | None = None
    """Instead of the rig file's ``[safety] follow_persist_s`` (for a simulated link only)."""
    paper_faithful: bool = False
    """The paper's strictly sequential Algorithm 1 (``--paper-faithful``): a baseline."""
    expected_penetration_m_s: float | None = None
    """Instead of the rig file's ``[control] expected_penetration_m_s``: the site's rock (the
    round time is predicted with it until holes are drilled)."""
    command_key: Path | None = None
    """The key the server signs start, resume and reset with (:mod:`controller.approval`);
    without one, those commands are taken unsigned (the command line allows that only with
    ``--insecure``, and warns)."""


class ControllerNode:
    def __init__(self, config: NodeConfig, rig: RigModel | None = None) -> None:
        self.cfg = config
        self.rig = rig or load_rig(config.rig_file)
        control_update = {
            k: v
            for k, v in (
                ("feedback_timeout_s", config.feedback_timeout_s),
                ("expected_penetration_m_s", config.expected_penetration_m_s),
            )
            if v is not None
        }
        if control_update:
            control = self.rig.control.model_copy(update=control_update)
            self.rig = self.rig.model_copy(update={"control": control})
        safety_update = {
            k: v
            for k, v in (
                ("supervision_timeout_s", config.supervision_timeout_s),
                ("link_jitter_s", config.link_jitter_s),
                ("follow_persist_s", config.follow_persist_s),
            )
            if v is not None
        }
        if safety_update:
            safety = self.rig.safety.model_copy(update=safety_update)
            self.rig = self.rig.model_copy(update={"safety": safety})
        print(
            f"jumbo controller: CAN feedback timeout {self.rig.control.feedback_timeout_s * 1000:.0f} ms, "
            f"link jitter allowed {self.rig.safety.link_jitter_s * 1000:.0f} ms, "
            f"follow miss persists {self.rig.safety.follow_persist_s * 1000:.0f} ms",
            file=sys.stderr,
            flush=True,
        )
        self.port = CanPort(config.can)
        self.loop = ControlLoop(
            self.rig, self.port, Sequencer(self.rig, paper_faithful=config.paper_faithful)
        )
        self.journal_state = Journal.replay(config.journal)
        self.journal = Journal(config.journal)
        verifier = None
        self._command_key = None if config.command_key is None else load_key(config.command_key)
        if self._command_key is not None:
            verifier = Verifier(
                self._command_key,
                seen=dict(self.journal_state.approvals_used),
                on_use=self._journal_approval,
            )
            print(
                f"jumbo controller: start, resume, reset and a calibration's poses need the server's signature ({config.command_key})",
                file=sys.stderr,
            )
        self.commands = CommandHandler(self.loop.seq, config.rig_id, verifier)
        self.poses = PoseSession(self.rig, config.rig_id, verifier)
        """A commissioning's pose program (``cmd/calibrate``), ticked instead of the sequencer."""
        self._seq_no = 0
        self._boot = uuid.uuid4().hex[:12]
        self._supervised = False
        self._cycle_starts: deque[float] = deque(maxlen=round(5.0 * self.rig.control.rate_hz))
        self._warm_up()
        self._restore()
        # Online (liveliness declared) only once warm: a check asked of a cold controller would
        # wait for numba's compile, and its asker gives up after 5 s.
        self.link = RigLink(
            config.rig_id,
            config.zenoh,
            self._describe,
            self._check,
            self._command_key,
            prepare=self.commands.price_start,  # a start's prediction, not in a cycle
        )

    def _warm_up(self) -> None:
        """Load the compiled kinematics and plan one move now: the first call costs up to seconds
        (numba's cache, or a compile), which inside a cycle would starve the feedback timeout,
        and inside a check's reply would outlast the asker's timeout."""
        collar = np.array([[11.0, 0.5, 2.0]])
        [r] = check_holes(self.rig, ["warm-up"], collar, collar + [4.0, 0.0, 0.0])
        many = np.repeat(collar, NOGIL_BATCH, axis=0)  # a check's batch: the other kernel
        check_holes(self.rig, ["warm-up"] * NOGIL_BATCH, many, many + [4.0, 0.0, 0.0])
        from controller.trajectory import plan_move
        from controller.workspace import fit_face, move_clearance

        move = plan_move(self.rig, np.zeros(len(self.rig.joints)), np.array(r.joints))
        move_clearance(self.rig, fit_face(collar, collar + [4.0, 0.0, 0.0]), move, 0.0)

    # ----- journal -------------------------------------------------------------------------
    def _journal_approval(self, nonce: str, exp_unix_s: float) -> None:
        """An accepted approval's nonce, on disk before the command acts (a restart keeps
        refusing its replay)."""
        self.journal.append({"kind": "approval_used", "nonce": nonce, "exp": exp_unix_s})

    def _restore(self) -> None:
        st = self.journal_state
        if not st.active:
            return
        self.loop.seq.restore_journal(st)

    # ----- queries answered in the Zenoh thread ----------------------------------------------
    def _describe(self) -> dict[str, Any]:
        return wire.DescribeReply(
            rig_id=self.cfg.rig_id,
            rig=self.rig.model_dump(mode="json"),
            urdf=to_urdf(self.rig),
            paper_faithful=self.cfg.paper_faithful,
        ).model_dump(mode="json")

    def _check(self, msg: wire.CheckCmd) -> dict[str, Any]:
        """Per hole: reachable or why not, joints, feeder telescope, and the estimated boom move
        time (Ruckig, time-optimal) from the previous reachable hole in the given order (the
        first from the parked pose, all joints 0). Retract, collaring and drilling are not in it.
        The joints and the telescope's extension are those the round drills from (with the feed
        reserve, unless the controller runs the paper's Algorithm 1)."""
        from controller.trajectory import plan_move

        collars = np.array([h.collar for h in msg.holes])
        toes = np.array([h.toe for h in msg.holes])
        reserve = feed_reserve_m(self.rig, self.cfg.paper_faithful)
        res = check_holes(self.rig, [h.id for h in msg.holes], collars, toes, reserve_m=reserve)
        out: list[wire.HoleCheck] = []
        q_prev = np.zeros(len(self.rig.joints))
        for r in res:
            move_s = None
            if r.reachable:
                q = np.array(r.joints)
                move_s = plan_move(self.rig, q_prev, q).duration_s
                q_prev = q
            out.append(
                wire.HoleCheck(
                    id=r.id,
                    reachable=r.reachable,
                    reason=r.reason,
                    joints=tuple(float(v) if np.isfinite(v) else None for v in r.joints),
                    feeder_telescope_m=r.feeder_telescope_m,
                    move_s=move_s,
                )
            )
        total = float(sum(h.move_s or 0.0 for h in out))
        return wire.CheckReply(holes=tuple(out), move_total_s=total).model_dump(mode="json")

    # ----- commands, on the control loop's thread --------------------------------------------
    def _supervision_age_s(self) -> float | None:
        hb = self.link.last_heartbeat_s
        return None if hb is None else time.monotonic() - hb

    def _handle(self, cmd: Command) -> None:
        fb = self.loop.feedback(self.loop.t_s)
        age = self._supervision_age_s()
        reply = self.poses.route(cmd.verb, cmd.msg, fb, age, self.loop.seq)
        if reply is None:
            reply = self.commands.handle(cmd.verb, cmd.msg, fb, age, cmd.prepared)
        if not reply.ok:  # a forged or replayed command among them: the field engineer's record
            print(f"jumbo controller: refused {cmd.verb}: {reply.reason}", file=sys.stderr)
        cmd.answer(reply)

    def _publish_events(self) -> None:
        for ev in [*self.loop.drain_events(), *self._drain_pose_events()]:
            if ev.kind in JOURNALED:
                self.journal.append(ev.record())  # on disk before anyone hears of it
            if ev.kind in LOGGED:  # the field engineer's record of every stop, in the process log
                print(
                    f"jumbo controller: t {ev.t_s:.2f} s {ev.kind}: {json.dumps(ev.record())}",
                    file=sys.stderr,
                )
            self._seq_no += 1
            self.link.publish_event(
                wire.Event(
                    rig_id=self.cfg.rig_id,
                    boot=self._boot,
                    seq=self._seq_no,
                    kind=ev.kind,
                    t_s=ev.t_s,
                    data=ev.data.model_dump(mode="json"),
                )
            )

    def _pose_tick(self, t_s: float, age: float | None, fb: Feedback) -> Outputs:
        return self.poses.tick_with(self.loop.seq, t_s, fb, age)

    def _drain_pose_events(self) -> list[Any]:
        ev, self.poses.events = self.poses.events, []
        return ev

    def state(self) -> wire.State:
        seq = self.loop.seq
        periods = np.diff(np.asarray(self._cycle_starts)) * 1e3
        p50, p99 = (
            (float(np.median(periods)), float(np.percentile(periods, 99)))
            if len(periods)
            else (0.0, 0.0)
        )
        fb = self.loop.feedback(self.loop.t_s)
        hole = seq.holes[seq.index].id if seq.index < len(seq.holes) else None
        faults = [seq.fault_reason] if seq.phase in STOPPED and seq.fault_reason else []
        return wire.State(
            rig_id=self.cfg.rig_id,
            t_s=self.loop.t_s,
            phase=CALIBRATING
            if self.poses.active
            else ("ESTOP" if seq.estop_latched else seq.phase.name),
            round_id=self.poses.session_id if self.poses.active else seq.round_id,
            hole=hole,
            joints=tuple(float(v) for v in np.nan_to_num(fb.q)),
            q7_m=float(np.nan_to_num(fb.q7_m)),
            rock_drill_m=float(np.nan_to_num(fb.rock_drill_m)),
            valves=tuple(self.loop.last_outputs.valves),
            faults=tuple(faults),
            drilled=tuple(seq.drilled),
            skipped=tuple(seq.skipped),
            supervised=self._supervised,
            machine_ok=fb.fresh and fb.auto_mode and not fb.estop,
            sent_unix_s=time.time(),
            cycle_p50_ms=p50,
            cycle_p99_ms=p99,
        )

    def run(self, stop: threading.Event | SignalStop) -> None:
        if self.cfg.rt_priority:
            enter_realtime("controller", self.cfg.rt_priority)
        dt = 1.0 / self.rig.control.rate_hz
        period = dt / self.cfg.time_scale
        t0 = time.monotonic()
        next_state = 0.0
        k = 0
        while not stop.is_set():
            k += 1
            deadline = t0 + k * period
            self._cycle_starts.append(time.monotonic())
            for cmd in self.link.take_commands():
                self._handle(cmd)
            age = self._supervision_age_s()
            self._supervised = age is not None and age <= self.rig.safety.supervision_timeout_s
            # Time is the scaled wall clock, not a cycle count: a stalled cycle must look stale.
            t_s = max(self.loop.t_s + 1e-6, (time.monotonic() - t0) * self.cfg.time_scale)
            if self.poses.active:
                self.loop.exchange(t_s, functools.partial(self._pose_tick, t_s, age))
            else:
                self.loop.tick(t_s, age)
            self._publish_events()
            now = time.monotonic()
            if now >= next_state:
                self.link.publish_state(self.state())
                # a fixed schedule (not now + period): 20 Hz exactly, not 20 Hz less a cycle
                next_state = max(next_state + STATE_PERIOD_S, now - STATE_PERIOD_S)
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def close(self) -> None:
        self.link.close()
        self.port.close()
        self.journal.close()


def main(config: NodeConfig) -> int:
    stop = stop_on_signals()
    svc = ControllerNode(config)
    try:
        svc.run(stop)
    finally:
        svc.close()
    return 0
