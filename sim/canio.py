"""The simulator's side of the CAN contract: commands in, feedback out, through python-can.

It reads the same DBC file as the controller (data, found next to the controller's package) with
cantools; it imports no controller code.
"""

from __future__ import annotations

import copy
from importlib.resources import files
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np

from sim.rig import SimRig


def open_bus(interface: str, channel: str) -> can.BusABC:
    """The simulated machine's side of a CAN bus (python-can): ``virtual`` in one process,
    ``remote`` to a ``jumbo hub``, ``socketcan`` on a vcan."""
    return can.Bus(interface=interface, channel=channel)


def dbc_path() -> Path:
    return Path(str(files("controller") / "can" / "jumbo.dbc"))


class SimCanNode:
    """Wires a :class:`SimRig` to a python-can bus: one :meth:`step` per physics step."""

    def __init__(self, rig: SimRig, bus: can.BusABC) -> None:
        self.rig = rig
        self.bus = bus
        db = cantools.database.load_file(str(dbc_path()))
        assert isinstance(db, cantools.database.can.Database)
        self.db = db
        self._msgs = {m.name: m for m in self.db.messages}
        # Every signal of the contract has its [min|max]; a DBC without them is refused here.
        self._ranges: dict[str, list[tuple[str, float, float]]] = {
            m.name: [(sg.name, float(sg.minimum), float(sg.maximum)) for sg in m.signals]  # type: ignore[arg-type]
            for m in self.db.messages
        }
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self.valves = self._signals("ValveCmdBoom", "ValveCmdFeed")
        """Joints 1–7 and the rock-drill feed, as the DBC lists them."""
        self.positions = self._signals("JointPosBoom", "JointPosFeed")
        """Joints 1–7 and the rock drill."""
        self._valves = np.zeros(8)
        self.rx_errors = 0

    def _signals(self, *messages: str) -> tuple[str, ...]:
        """The messages' signals in bit order: the DBC is the one list of the axes."""
        return tuple(
            sg.name
            for name in messages
            for sg in sorted(self._msgs[name].signals, key=lambda sg: sg.start)
        )

    def receive(self) -> None:
        """Take every command frame that arrived (each :meth:`step` does this first)."""
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                break
            m = self._by_id.get(msg.arbitration_id)
            if m is None:
                continue
            try:
                decoded = m.decode(bytes(msg.data), decode_choices=False)
                assert isinstance(decoded, dict)
                sig: dict[str, Any] = decoded
            except Exception:  # a corrupt frame is counted and dropped, as a real ECU does
                self.rx_errors += 1
                continue
            if m.name == "ValveCmdBoom":
                self._valves[:4] = [sig[k] for k in self.valves[:4]]
            elif m.name == "ValveCmdFeed":
                self._valves[4:] = [sig[k] for k in self.valves[4:]]
            elif m.name == "DrillCmd":
                self.rig.set_drill(
                    bool(sig["percussion"]), bool(sig["rotation"]), bool(sig["flushing"])
                )
            elif m.name == "CtrlHeartbeat":
                self.rig.controller_alive(int(sig["ctrl_alive"]), bool(sig["motion_enable"]))
        self.rig.set_valves(self._valves)

    def rebound(self, rig: SimRig, bus: can.BusABC) -> SimCanNode:
        """This node (its DBC and last valve commands) wired to another rig and bus."""
        node = copy.copy(self)
        node.rig, node.bus, node._valves = rig, bus, self._valves.copy()
        return node

    def _send(self, name: str, signals: dict[str, float]) -> None:
        m = self._msgs[name]
        for sig, lo, hi in self._ranges[name]:  # strict, as cantools' strict=True, but cheaper
            if not lo <= signals[sig] <= hi:
                raise ValueError(f"{name}: {sig} = {signals[sig]} outside [{lo}, {hi}]")
        self.bus.send(
            can.Message(
                arbitration_id=m.frame_id,
                data=m.encode(signals, strict=False),
                is_extended_id=False,
            )
        )

    def step(self, dt: float) -> None:
        self.receive()
        self.rig.step(dt)
        s = self.rig.sensors()
        if self.rig.faults.silent:
            return
        q = s.q
        missing = self.rig.faults.missing_frames
        if "JointPosBoom" not in missing:
            self._send("JointPosBoom", dict(zip(self.positions[:4], q[:4].tolist(), strict=True)))
        if "JointPosFeed" not in missing:
            self._send(
                "JointPosFeed",
                {
                    **dict(zip(self.positions[4:7], q[4:].tolist(), strict=True)),
                    self.positions[7]: s.rock_drill_m,
                },
            )
        if "FeedStatus" not in missing:
            self._send(
                "FeedStatus",
                {"feed_pressure": s.feed_pressure_bar, "feeder_contact": int(s.contact)},
            )
        if "MachineStatus" in missing:
            return
        self._send(
            "MachineStatus",
            {
                "estop": int(s.estop),
                "hydraulics_on": int(s.hydraulics_on),
                "auto_mode": int(s.auto_mode),
                "rig_alive": s.alive,
            },
        )
