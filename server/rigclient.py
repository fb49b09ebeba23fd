"""One rig as a round driver sees it (``jumbo round``, the tests, the link bench): its latest
state, every event in arrival order, commands, and a supervision heartbeat once started. A thin
view of :class:`~server.rigs.RigHub`, the server's one Zenoh module."""

from __future__ import annotations

import threading
import time
from typing import Any

from controller import schema
from controller.link import ZenohConfig
from controller.schema import Reply
from server.rigs import RigHub


class RigClient:
    def __init__(
        self,
        rig_id: str,
        config: ZenohConfig,
        command_key: bytes | None = None,
        supervision_period_s: float = 0.1,
    ) -> None:
        self.rig_id = rig_id
        self.events: list[schema.Event] = []
        self._lock = threading.Lock()
        self.hub = RigHub(
            (rig_id,),
            config,
            self._on_event,
            supervision_period_s=supervision_period_s,
            command_key=command_key,
            supervise=False,
        )

    @property
    def state(self) -> schema.State | None:
        """The latest state, however old."""
        return self.hub.states.get(self.rig_id)

    def _on_event(self, ev: schema.Event) -> None:
        with self._lock:
            self.events.append(ev)

    def events_of(self, kind: str) -> list[schema.Event]:
        with self._lock:
            return [e for e in self.events if e.kind == kind]

    def online(self) -> bool:
        return self.hub.online(self.rig_id)

    def wait_online(self, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.online():
                return True
            time.sleep(0.1)
        return False

    def command(
        self,
        verb: str,
        payload: dict[str, Any] | None = None,
        raw: bytes | None = None,
        timeout_s: float = 5.0,
    ) -> Reply:
        return self.hub.command(self.rig_id, verb, payload, timeout_s, raw=raw)

    def start_heartbeat(self) -> None:
        self.hub.supervise(True)

    def stop_heartbeat(self) -> None:
        self.hub.supervise(False)

    def close(self, timeout_s: float = 2.0) -> None:
        self.hub.close(timeout_s)
