"""The simulated machine's fault switches, set from outside its process: a small JSON file.

A field engineer rehearsing a fault, or a system test, writes (atomically: write, then rename)
for example ``{"frozen_sensors": true}`` or ``{"estop": true}`` (the e-stop button on the
machine) to the file ``jumbo sim --faults FILE`` watches; the simulator reads it within 0.1 s of
its change and sets :class:`sim.rig.Faults` to exactly what it says (a switch not named is off).
An empty or absent file is no fault. A file it cannot read is reported on stderr and changes
nothing: the machine keeps the switches it had.

Keys: ``frozen_sensors``, ``heartbeat_stopped`` (the machine's alive counter stops), ``estop``,
``manual``, ``silent`` (the CAN cable cut), ``stuck_valves`` (joint index 0–7 → valve value
−10000..10000).
"""

from __future__ import annotations

import json
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from sim.rig import Faults


class FaultSwitches(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    frozen_sensors: bool = False
    heartbeat_stopped: bool = False
    estop: bool = False
    manual: bool = False
    silent: bool = False
    stuck_valves: dict[int, float] = Field(default_factory=dict)

    def as_faults(self) -> Faults:
        for j, v in self.stuck_valves.items():
            if not (0 <= j <= 7 and -10000 <= v <= 10000):
                raise ValueError(f"stuck_valves: joint {j} valve {v}: expected 0..7 → ±10000")
        return Faults(
            frozen_sensors=self.frozen_sensors,
            heartbeat_stopped=self.heartbeat_stopped,
            stuck_valves=dict(self.stuck_valves),
            estop=self.estop,
            manual=self.manual,
            silent=self.silent,
        )


def read_faults(path: Path) -> Faults:
    """The switches the file names; raises ValueError naming the file and what was wrong."""
    try:
        text = path.read_text(encoding="utf-8") if path.exists() else ""
        doc = json.loads(text) if text.strip() else {}
        return FaultSwitches.model_validate(doc).as_faults()
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, ValidationError, ValueError) as exc:
        raise ValueError(f"{path}: not a fault file ({exc})") from exc


class FaultFileWatch:
    """Polled by the physics loop: a ``stat`` every ``every`` steps, a read only on a change."""

    def __init__(self, path: Path, every: int = 10) -> None:
        self.path, self.every = path, every
        self._k = 0
        self._seen: tuple[int, int] | None = None

    def poll(self) -> Faults | None:
        """New switches when the file changed (and reads), else None."""
        self._k += 1
        if self._k % self.every:
            return None
        try:
            st = self.path.stat()
            stamp = (st.st_mtime_ns, st.st_ino)
        except FileNotFoundError:
            stamp = (0, 0)
        if stamp == self._seen:
            return None
        self._seen = stamp
        return read_faults(self.path)
