"""The control loop: CAN feedback in, one sequencer tick, CAN commands out, every cycle.

It never blocks: :meth:`ControlLoop.tick` drains the frames that arrived since the last cycle,
judges their freshness (every feedback frame within ``feedback_timeout_s`` and the machine's
alive counter moving), ticks the :class:`~controller.sequencer.Sequencer` and sends its outputs.
In manual mode it sends no valve commands; the heartbeat goes out every cycle regardless.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controller.can.bus import CanPort
from controller.can.codec import JOINT_POSITIONS, JOINT_VALVES
from controller.model import RigModel
from controller.sequencer import Feedback, Outputs, Sequencer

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
        self.last_outputs = Outputs()
        self.t_s = 0.0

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
        q = np.array([s.get(n, np.nan) for n in JOINT_POSITIONS[:6]])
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
        )

    def _receive(self, t_s: float) -> None:
        for name, sig in self.port.poll():
            self.signals.update(sig)
            self.rx_t[name] = t_s
            if name == "MachineStatus":
                alive = int(sig["rig_alive"])
                if alive != self._alive:
                    self._alive, self._alive_t = alive, t_s

    def tick(self, t_s: float) -> Outputs:
        self.t_s = t_s
        self._receive(t_s)
        out = self.seq.tick(t_s, self.feedback(t_s))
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
            "CtrlHeartbeat", {"ctrl_alive": self._ctrl_alive, "ctrl_phase": int(out.phase)}
        )
        self.last_outputs = out
        return out

    def drain_events(self) -> list[dict[str, Any]]:
        ev, self.seq.events = self.seq.events, []
        return ev
