"""The control loop: CAN feedback in, one sequencer tick, CAN commands out, every cycle.

It never blocks: :meth:`ControlLoop.tick` drains the frames that arrived since the last cycle,
judges their freshness (every feedback frame within ``feedback_timeout_s`` and the machine's
alive counter moving), ticks the :class:`~controller.sequencer.Sequencer` and sends its outputs.
In manual mode it sends no valve commands; the heartbeat, with the motion enable (pilot pressure
on only while a phase moves the machine and no safety check has tripped), goes out every cycle
regardless.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from controller.can.bus import CanPort
from controller.can.codec import JOINT_POSITIONS, JOINT_VALVES
from controller.rig_model import RigModel
from controller.sequencer import Emitted, Feedback, Outputs, Sequencer

FEEDBACK_FRAMES = ("JointPosBoom", "JointPosFeed", "FeedStatus", "MachineStatus")


class ControlLoop:
    def __init__(self, rig: RigModel, port: CanPort, sequencer: Sequencer | None = None) -> None:
        self.rig = rig
        self.port = port
        self.seq = sequencer or Sequencer(rig)
        self.signals: dict[str, float] = {}
        self.rx_t: dict[str, float] = {}
        self._alive: int | None = None
        self._alive_t = -1e9
        self._ctrl_alive = 0
        self._count = 0
        """Machine cycles since the first MachineStatus (its alive counter, unwrapped)."""
        self._pos_count = 0
        self._offset = 0.0
        self._offset_unset = True
        self._sample_t: float | None = None
        self._sample_machine_t = 0.0
        self._sample_x: np.ndarray | None = None
        self._contact_closed = False
        self._q7_at_contact: float | None = None
        self._feed_pos_in_cycle = False
        """A JointPosFeed came since the last MachineStatus (this machine cycle's)."""
        self.last_outputs = Outputs()
        self.t_s = 0.0

    def copy_on(self, port: CanPort, sequencer: Sequencer) -> ControlLoop:
        """This loop's view of the machine (last signals, their times, the alive counters) on
        another port with another sequencer: a fork for simulation, never used on a rig."""
        new = ControlLoop(self.rig, port, sequencer)
        new.signals, new.rx_t = dict(self.signals), dict(self.rx_t)
        new._alive, new._alive_t, new._ctrl_alive = self._alive, self._alive_t, self._ctrl_alive
        new._count, new._pos_count, new._sample_t = self._count, self._pos_count, self._sample_t
        new._offset, new._offset_unset = self._offset, self._offset_unset
        new._sample_machine_t, new._sample_x = self._sample_machine_t, self._sample_x
        new._contact_closed, new._q7_at_contact = self._contact_closed, self._q7_at_contact
        new._feed_pos_in_cycle = self._feed_pos_in_cycle
        new.last_outputs, new.t_s = self.last_outputs, self.t_s
        return new

    def feedback(self, t_s: float) -> Feedback:
        timeout = self.rig.control.feedback_timeout_s
        stale = [n for n in FEEDBACK_FRAMES if t_s - self.rx_t.get(n, -1e9) > timeout]
        reason = ""
        if self.port.error and stale:
            reason = f"CAN bus down ({self.port.error}); no feedback for more than {timeout * 1000:.0f} ms"
        elif stale:
            reason = f"no {', '.join(stale)} for more than {timeout * 1000:.0f} ms"
        elif t_s - self._alive_t > timeout:
            reason = f"machine alive counter stuck for more than {timeout * 1000:.0f} ms"
        s = self.signals
        q = self.rig.joints_from_readings(np.array([s.get(n, np.nan) for n in JOINT_POSITIONS[:6]]))
        return Feedback(
            q=q,
            q7_m=s.get("pos_feeder_telescope", np.nan),
            rock_drill_m=s.get("pos_rock_drill", np.nan),
            feed_pressure_bar=s.get("feed_pressure", 0.0),
            contact=bool(s.get("feeder_contact", 0)),
            estop=bool(s.get("estop", 0)),
            auto_mode=bool(s.get("auto_mode", 0)),
            hydraulics_on=bool(s.get("hydraulics_on", 0)),
            fresh=not reason,
            stale_reason=reason,
            sample_t_s=self._sample_t,
            machine_t_s=self._sample_machine_t if self._sample_t is not None else None,
            sample_x=self._sample_x,
            q7_at_contact_m=self._q7_at_contact,
        )

    def _receive(self, t_s: float) -> None:
        """Take the frames that arrived. The machine sends its position frames and then its
        MachineStatus every ``feedback_period_s``, the alive counter +1 each time: positions are
        stamped with the machine's own cycle (the alive count they precede), mapped to this
        loop's clock at the least latency seen. A link that delivers in bursts then
        still gives the safety monitor true sample times."""
        period = self.rig.control.feedback_period_s
        for name, sig in self.port.poll():
            self.signals.update(sig)
            self.rx_t[name] = t_s
            if name == "MachineStatus":
                self._feed_pos_in_cycle = False  # the cycle ends with it
                alive = int(sig["rig_alive"])
                if alive != self._alive:
                    if self._alive is not None:
                        self._count += (alive - self._alive) % 256
                    self._alive, self._alive_t = alive, t_s
            elif name == "FeedStatus":
                # The touch where it happened: the telescope's reading of the machine cycle
                # whose FeedStatus first said contact (its JointPosFeed came just before), not
                # of the cycle this loop first looked at (a stalled cycle drains several). That
                # cycle's JointPosFeed lost: not known (NaN), never an older reading.
                closed = bool(sig["feeder_contact"])
                if closed and not self._contact_closed:
                    self._q7_at_contact = (
                        float(self.signals["pos_feeder_telescope"])
                        if self._feed_pos_in_cycle
                        else np.nan
                    )
                elif not closed:
                    self._q7_at_contact = None
                self._contact_closed = closed
            elif name == "JointPosBoom":
                self._pos_count = self._count + 1
            elif name == "JointPosFeed":
                self._feed_pos_in_cycle = True
                if self._count + 1 == self._pos_count:
                    # Both position frames of one machine cycle: a whole, consistent sample.
                    machine_t = self._pos_count * period
                    late = t_s - (self._offset + machine_t)
                    # Re-anchor only when a sample would be stamped after it arrived, or when the
                    # machine has fallen behind by more than the feedback timeout: between those,
                    # sample times advance exactly with the machine's own cycle count.
                    if self._offset_unset or late < 0 or late > self.rig.control.feedback_timeout_s:
                        self._offset, self._offset_unset = t_s - machine_t, False
                    self._sample_t = self._offset + machine_t
                    self._sample_machine_t = machine_t
                    x = np.array([self.signals[n] for n in JOINT_POSITIONS])
                    x[:6] = self.rig.joints_from_readings(x[:6])
                    self._sample_x = x

    def tick(self, t_s: float, supervision_age_s: float | None) -> Outputs:
        """One cycle at ``t_s``; ``supervision_age_s`` since the supervisor's last heartbeat."""
        return self.exchange(t_s, lambda fb: self.seq.tick(t_s, fb, supervision_age_s))

    def exchange(self, t_s: float, decide: Callable[[Feedback], Outputs]) -> Outputs:
        """One cycle at ``t_s`` with ``decide`` in the sequencer's place (the sequencer's own
        cycle, or a calibration's pose program): frames in, its outputs out."""
        self.t_s = t_s
        self._receive(t_s)
        out = decide(self.feedback(t_s))
        if out.send_valves:
            v = dict(zip(JOINT_VALVES, out.valves, strict=True))
            self.port.send("ValveCmdBoom", {k: v[k] for k in JOINT_VALVES[:4]})
            self.port.send("ValveCmdFeed", {k: v[k] for k in JOINT_VALVES[4:]})
            self.port.send(
                "DrillCmd",
                {
                    "percussion": int(out.percussion),
                    "rotation": int(out.rotation),
                    "flushing": int(out.flushing),
                },
            )
        self._ctrl_alive = (self._ctrl_alive + 1) % 256
        self.port.send(
            "CtrlHeartbeat",
            {
                "ctrl_alive": self._ctrl_alive,
                "ctrl_phase": int(out.phase),
                "motion_enable": int(out.motion_enable),
            },
        )
        self.last_outputs = out
        return out

    def drain_events(self) -> list[Emitted]:
        ev, self.seq.events = self.seq.events, []
        return ev
