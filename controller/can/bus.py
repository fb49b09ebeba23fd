"""The controller's CAN adapter: any python-can interface and channel, non-blocking.

``socketcan``/``can0`` on a real rig, ``virtual`` in tests, ``remote`` (python-can-remote) for a
simulator in another process. The control loop calls :meth:`CanPort.poll` once per cycle (never
waits) and :meth:`CanPort.send` for each command.
"""

from __future__ import annotations

import contextlib
import threading
from dataclasses import dataclass
from typing import Any

import can

from controller.can.codec import decode, encode


@dataclass(frozen=True)
class CanConfig:
    interface: str = "virtual"
    channel: str = "jumbo"
    bitrate: int | None = None


# What a failing bus raises depends on the interface: python-can's CanError, the OS's socket
# errors, python-can-remote's WebsocketClosed (a bare Exception). Any of them means "bus down".
BUS_FAILURES: tuple[type[BaseException], ...] = (Exception,)


class CanPort:
    """A bus that fails (cable cut, hub gone) does not raise into the control loop: the port
    records :attr:`error`, returns no frames and sends nothing, and the loop's feedback timeout
    turns the silence into a fault stop. Encoding errors are raised before the bus is touched:
    they are our bug, not the bus's."""

    def __init__(self, config: CanConfig) -> None:
        kwargs: dict[str, Any] = {"interface": config.interface, "channel": config.channel}
        if config.bitrate:
            kwargs["bitrate"] = config.bitrate
        self._bus = can.Bus(**kwargs)
        self.error: str | None = None

    def send(self, name: str, signals: dict[str, float]) -> None:
        frame_id, data = encode(name, signals)  # a contract violation is our bug: it raises
        if self.error is not None:
            return
        try:
            self._bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
        except BUS_FAILURES as exc:
            self.error = f"send failed: {exc or type(exc).__name__}"

    def poll(self) -> list[tuple[str, dict[str, Any]]]:
        """Every frame waiting now, decoded; unknown ids are dropped."""
        out: list[tuple[str, dict[str, Any]]] = []
        if self.error is not None:
            return out
        while True:
            try:
                msg = self._bus.recv(timeout=0.0)
            except BUS_FAILURES as exc:
                self.error = f"receive failed: {exc or type(exc).__name__}"
                return out
            if msg is None:
                return out
            decoded = decode(msg.arbitration_id, bytes(msg.data))
            if decoded is not None:
                out.append(decoded)

    def close(self, timeout_s: float = 1.0) -> None:
        """Shut the bus down, giving up after ``timeout_s``: python-can-remote's shutdown waits
        for the hub's close reply forever when the hub is gone."""

        def shutdown() -> None:
            with contextlib.suppress(*BUS_FAILURES):
                self._bus.shutdown()

        t = threading.Thread(target=shutdown, name="can-shutdown", daemon=True)
        t.start()
        t.join(timeout_s)
