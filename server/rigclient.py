"""A small Zenoh client for one rig, shared by ``jumbo round`` and (later) the server.

Commands are Zenoh queries (``cmd/<verb>``) answered with a :class:`~controller.schema.Reply`;
state and events arrive by subscription; the supervision heartbeat is published here.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from controller import schema
from controller.link import ZenohConfig, open_session, rig_key
from controller.schema import Reply


class RigClient:
    def __init__(self, rig_id: str, config: ZenohConfig) -> None:
        self.rig_id = rig_id
        self.session = open_session(config, f"client of {rig_id}")
        self.state: schema.State | None = None
        self.events: list[schema.Event] = []
        self._lock = threading.Lock()
        self._on_event: Callable[[schema.Event], None] | None = None
        self._subs = [
            self.session.declare_subscriber(rig_key(rig_id, "state"), self._state),
            self.session.declare_subscriber(rig_key(rig_id, "event"), self._event),
        ]
        self._hb = self.session.declare_publisher(rig_key(rig_id, "supervisor"))
        self._hb_seq = 0
        self._hb_stop = threading.Event()
        self._hb_thread: threading.Thread | None = None

    def _state(self, sample: zenoh.Sample) -> None:
        with contextlib.suppress(schema.SchemaError):
            self.state = schema.parse(schema.State, sample.payload.to_bytes())

    def _event(self, sample: zenoh.Sample) -> None:
        try:
            ev = schema.parse(schema.Event, sample.payload.to_bytes())
        except schema.SchemaError:
            return
        with self._lock:
            self.events.append(ev)

    def online(self) -> bool:
        return any(
            r.ok is not None
            for r in self.session.liveliness().get(rig_key(self.rig_id, "alive"), timeout=1.0)
        )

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
        body = raw if raw is not None else schema.dump(schema.COMMANDS[verb](**(payload or {})))
        for r in self.session.get(
            rig_key(self.rig_id, f"cmd/{verb}"), payload=body, timeout=timeout_s
        ):
            if r.ok is not None:
                return schema.parse(Reply, r.ok.payload.to_bytes())
        return Reply(ok=False, reason=f"no reply from rig {self.rig_id} within {timeout_s} s")

    def heartbeat_once(self) -> None:
        self._hb_seq += 1
        self._hb.put(schema.dump(schema.Heartbeat(seq=self._hb_seq)))

    def start_heartbeat(self, period_s: float = 0.1) -> None:
        def beat() -> None:
            while not self._hb_stop.wait(period_s):
                self.heartbeat_once()

        self._hb_stop.clear()
        self._hb_thread = threading.Thread(target=beat, daemon=True)
        self._hb_thread.start()

    def stop_heartbeat(self) -> None:
        self._hb_stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join()

    def events_of(self, kind: str) -> list[schema.Event]:
        with self._lock:
            return [e for e in self.events if e.kind == kind]

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the heartbeat and close the session, waiting at most ``timeout_s`` for Zenoh
        (its close waits for its own threads, which a loaded machine can hold up)."""
        self.stop_heartbeat()
        closer = threading.Thread(target=self.session.close, name="zenoh-close", daemon=True)
        closer.start()
        closer.join(timeout_s)
