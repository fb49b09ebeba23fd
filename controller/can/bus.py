"""The controller's CAN adapter: any python-can interface and channel, non-blocking.

``socketcan``/``can0`` on a real rig, ``virtual`` in tests, ``remote`` (python-can-remote) for a
simulator in another process. The control loop calls :meth:`CanPort.poll` once per cycle (never
waits) and :meth:`CanPort.send` for each command.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import can

from controller.can.codec import decode, encode


@dataclass(frozen=True)
class CanConfig:
    interface: str = "virtual"
    channel: str = "jumbo"
    bitrate: int | None = None


class CanPort:
    def __init__(self, config: CanConfig) -> None:
        kwargs: dict[str, Any] = {"interface": config.interface, "channel": config.channel}
        if config.bitrate:
            kwargs["bitrate"] = config.bitrate
        self._bus = can.Bus(**kwargs)

    def send(self, name: str, signals: dict[str, float]) -> None:
        frame_id, data = encode(name, signals)
        self._bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    def poll(self) -> list[tuple[str, dict[str, Any]]]:
        """Every frame waiting now, decoded; unknown ids are dropped."""
        out: list[tuple[str, dict[str, Any]]] = []
        while True:
            msg = self._bus.recv(timeout=0.0)
            if msg is None:
                return out
            decoded = decode(msg.arbitration_id, bytes(msg.data))
            if decoded is not None:
                out.append(decoded)

    def close(self) -> None:
        self._bus.shutdown()
