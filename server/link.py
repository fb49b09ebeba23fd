"""The server's Zenoh side, its only module importing zenoh: one session for every rig it
supervises (:class:`RigHub`), and :class:`RigClient`, one rig seen through a hub of its own.

- Liveliness (``jumbo/rig/<id>/alive``, with history) says which rigs are online.
- State (``jumbo/rig/<id>/state``) is kept latest-wins per rig with its arrival time.
- Events (``jumbo/rig/<id>/event``) are handed to ``on_event`` (the server stores them) on one
  worker thread, in arrival order, so a slow database never blocks Zenoh's threads; other
  database work (``defer``) joins the same queue.
- A rig that comes online (the server started, the controller restarted, a link came back) is
  handed to ``on_online`` on the worker: the server asks it for the events it missed.
- The supervision heartbeat goes to every configured rig every ``supervision_period_s``: while
  this server lives, its rigs are supervised; if it dies they hold after their timeout. The
  server's hub sends it from a process of its own (:mod:`server.heartbeat`, its own GIL), which
  the hub's thread tells every period that it still supervises; ``jumbo round`` and the tests'
  hubs send it from that thread.
"""

from __future__ import annotations

import logging
import math
import queue
import secrets
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from controller import wire
from controller.approval import derive_rig_key
from controller.link import ZenohConfig, open_session, rig_key
from controller.msgauth import genuine, reply_context
from controller.rt_priority import request_realtime
from controller.wire import Reply
from server.heartbeat import HEARTBEAT_PRIORITY, HEARTBEAT_SEND_LATE_S, Heartbeat

log = logging.getLogger("jumbo.server")

NO_REPLY = "no_reply"
"""In the data of the refusal :meth:`RigHub.command` makes when no reply came (the rig's own
replies never reach the API with it: they are the rig's)."""


def no_reply(rig_id: str, timeout_s: float) -> Reply:
    """What :meth:`RigHub.command` answers when the rig said nothing within ``timeout_s``: the
    command may have reached it, and it may have acted (:func:`unanswered`)."""
    reason = f"no reply from rig {rig_id} within {timeout_s} s"
    return Reply(ok=False, reason=reason, data={NO_REPLY: True})


def unanswered(reply: Reply) -> bool:
    """Whether ``reply`` is :func:`no_reply`'s: not a refusal by the rig."""
    return not reply.ok and reply.data.get(NO_REPLY) is True


def _attached(sample: zenoh.Sample) -> bytes | None:
    att = sample.attachment
    return None if att is None else att.to_bytes()


def _rig_of(key: str) -> str:
    return key.split("/")[2]  # jumbo/rig/<rig_id>/...


class RigHub:
    def __init__(
        self,
        rig_ids: tuple[str, ...],
        config: ZenohConfig,
        on_event: Callable[[wire.Event], None],
        on_state: Callable[[wire.State], None] | None = None,
        supervision_period_s: float = 0.1,
        on_online: Callable[[RigHub, str], None] | None = None,
        on_offline: Callable[[str], None] | None = None,
        command_key: bytes | None = None,
        supervise: bool = True,
        heartbeat_process: bool = False,
    ) -> None:
        """``heartbeat_process``: the heartbeat from :mod:`server.heartbeat` (the server's), not
        from this process's thread; it needs ``connect`` endpoints (a router) and no ``listen``
        (the process opens a session of its own beside this one)."""
        self.rig_ids = rig_ids
        self._keys = (
            None if command_key is None else {r: derive_rig_key(command_key, r) for r in rig_ids}
        )
        """With the master command key, a state, event or reply counts only if that rig's
        controller signed it with its own key (controller/msgauth.py, controller/approval.py); a
        foreign one is dropped and counted in ``refused``."""
        self.refused: dict[str, int] = {}
        self.session = open_session(config, "server")
        self.states: dict[str, wire.State] = {}
        self.state_rx_s: dict[str, float] = {}
        self.alive: set[str] = set()
        self._on_event, self._on_state = on_event, on_state
        self._on_online, self._on_offline = on_online, on_offline
        self._work: queue.Queue[Callable[[], None] | None] = queue.Queue()
        self._stop = threading.Event()
        self._supervising = threading.Event()
        """While set, the heartbeat goes out (from the start unless ``supervise=False``)."""
        if supervise:
            self._supervising.set()
        # one subscription per rig and leaf, never a wildcard: a rig's access control (and a
        # router's) admits declarations on that rig's own keys only (controller/zenoh_access.py)
        self._subs = [
            sub
            for r in rig_ids
            for sub in (
                self.session.declare_subscriber(rig_key(r, "state"), self._state),
                self.session.declare_subscriber(rig_key(r, "event"), self._event),
                self.session.liveliness().declare_subscriber(
                    rig_key(r, "alive"), self._liveliness, history=True
                ),
            )
        ]
        self._heartbeat: Heartbeat | None = None
        self._hb: dict[str, Any] = {}
        if heartbeat_process:
            if config.listen or not config.connect:
                raise ValueError("a heartbeat process needs connect endpoints and no listen ones")
            self._heartbeat = Heartbeat(rig_ids, config, supervision_period_s, self._supervising)
            self._heartbeat.pulse()
        else:
            self._hb = {
                r: self.session.declare_publisher(rig_key(r, "supervisor")) for r in rig_ids
            }
        self._threads = [
            threading.Thread(target=self._worker, name="rig-events", daemon=True),
            threading.Thread(
                target=self._beat, args=(supervision_period_s,), name="rig-hb", daemon=True
            ),
        ]
        for t in self._threads:
            t.start()

    # ----- Zenoh callbacks: parse and hand over, nothing else ---------------------------------
    def _from_controller(self, sample: zenoh.Sample, what: str) -> bytes | None:
        """The sample's payload if its rig's controller sent it, else ``None`` (logged)."""
        key, body = str(sample.key_expr), sample.payload.to_bytes()
        if self._keys is None:
            return body
        rig = _rig_of(key)
        if rig in self._keys and genuine(self._keys[rig], key, body, _attached(sample)):
            return body
        self._refuse(key, f"{what} not signed by the rig's controller")
        return None

    def _refuse(self, key: str, why: str) -> None:
        n = self.refused[key] = self.refused.get(key, 0) + 1
        if n == 1 or n % 1000 == 0:
            log.warning("refused %s on %s (%d so far)", why, key, n)

    def _state(self, sample: zenoh.Sample) -> None:
        body = self._from_controller(sample, "state")
        if body is None:
            return
        try:
            st = wire.parse(wire.State, body)
        except wire.SchemaError as exc:
            self._refuse(str(sample.key_expr), f"state that does not parse ({exc})")
            return
        if st.rig_id != _rig_of(str(sample.key_expr)):
            self._refuse(str(sample.key_expr), f"state of rig {st.rig_id!r}: not this key's rig")
            return
        self.states[st.rig_id] = st
        self.state_rx_s[st.rig_id] = time.monotonic()
        if self._on_state is not None:
            self._on_state(st)

    def _event(self, sample: zenoh.Sample) -> None:
        body = self._from_controller(sample, "event")
        if body is None:
            return
        try:
            ev = wire.parse(wire.Event, body)
        except wire.SchemaError as exc:  # a newer controller's kind among them: logged
            self._refuse(str(sample.key_expr), f"event that does not parse ({exc})")
            return
        if ev.rig_id != _rig_of(str(sample.key_expr)):
            self._refuse(str(sample.key_expr), f"event of rig {ev.rig_id!r}: not this key's rig")
            return
        self._work.put(lambda: self._on_event(ev))

    def _liveliness(self, sample: zenoh.Sample) -> None:
        rig = _rig_of(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT:
            self.alive.add(rig)
            if self._on_online is not None:
                on_online = self._on_online
                self._work.put(lambda: on_online(self, rig))  # catch up on what was missed
        else:
            self.alive.discard(rig)
            if self._on_offline is not None:
                on_offline = self._on_offline
                self._work.put(lambda: on_offline(rig))

    # ----- workers ---------------------------------------------------------------------------
    def defer(self, job: Callable[[], None]) -> None:
        """Run ``job`` on the worker thread, after every event that arrived before it."""
        self._work.put(job)

    def _worker(self) -> None:
        while True:
            job = self._work.get()
            if job is None:
                return
            try:
                job()
            except Exception:  # logged; the next event must still be stored
                logging.getLogger("jumbo.server").exception("rig event job failed")

    def _beat(self, period_s: float) -> None:
        # the heartbeat is what keeps the rigs supervised: a busy server (uploads, hashing, a
        # test run beside it) must not hold it past their 0.5 s timeout, or they pause
        if self._heartbeat is None:
            log.info("supervision heartbeat: %s", request_realtime(HEARTBEAT_PRIORITY))
        else:  # no real-time priority: the process has 2 s of patience, and a process this
            # thread starts again must not inherit it while Python starts
            log.info("supervision heartbeat: from process %d", self._heartbeat.proc.pid)
        seq = 0
        due = time.monotonic() + period_s
        while not self._stop.wait(max(0.0, due - time.monotonic())):
            now = time.monotonic()
            late_s, due = now - due, max(due, now) + period_s
            if late_s > HEARTBEAT_SEND_LATE_S:  # held past its time: the CPU or the GIL, in the log
                log.warning("supervision heartbeat %.2f s late (this process was held)", late_s)
            if self._heartbeat is not None:  # the process beats; it only needs to hear from us
                self._heartbeat.pulse()
                continue
            if not self._supervising.is_set():
                continue
            seq += 1
            body = wire.dump(wire.Heartbeat(seq=seq))
            for pub in self._hb.values():
                pub.put(body)

    def supervise(self, on: bool) -> None:
        """Send the supervision heartbeat (``True``) or stop it: the rigs then hold after their
        supervision timeout, as when this process dies."""
        if on:
            self._supervising.set()
        else:
            self._supervising.clear()
        if self._heartbeat is not None:
            self._heartbeat.pulse()  # at once, not at the next period

    # ----- the API the server uses --------------------------------------------------------------
    def online(self, rig_id: str) -> bool:
        return rig_id in self.alive

    def state(self, rig_id: str, max_age_s: float = 2.0) -> wire.State | None:
        """The rig's latest state if it arrived within ``max_age_s``."""
        t = self.state_rx_s.get(rig_id)
        if t is None or time.monotonic() - t > max_age_s:
            return None
        return self.states.get(rig_id)

    def wait_supervised(self, rig_id: str, timeout_s: float = 2.0) -> bool:
        """Wait, at most ``timeout_s``, until the rig's latest state says it hears this server's
        heartbeat. A link that comes back (a router restarted) brings the rig's state and its
        liveliness a moment before the rig has seen a beat, and the rig refuses to be moved until
        it has: an operator's resume in that moment waits instead of being refused. Blocking:
        from the request threads only, never the event loop."""
        t0 = time.monotonic()
        end = t0 + timeout_s
        while True:
            st, rx = self.state(rig_id), self.state_rx_s.get(rig_id, -math.inf)
            if st is not None and st.supervised and rx >= t0:  # said since the wait began
                return True
            if time.monotonic() >= end:
                return False
            time.sleep(0.02)

    def command(
        self,
        rig_id: str,
        verb: str,
        payload: dict[str, Any] | None = None,
        timeout_s: float = 5.0,
        raw: bytes | None = None,
    ) -> Reply:
        """``verb`` with ``payload`` (or the bytes ``raw`` as they are: a test of what the
        controller does with a malformed command) to the rig's ``cmd/<verb>``; its signed reply,
        or a refusal saying none came within ``timeout_s``."""
        body = raw if raw is not None else wire.dump(wire.COMMANDS[verb](**(payload or {})))
        key = rig_key(rig_id, f"cmd/{verb}")
        nonce = secrets.token_hex(16).encode()  # a recorded reply answers no later question
        # every reply, not the first per key: an impostor's must not displace the rig's
        replies = self.session.get(
            key,
            payload=body,
            attachment=nonce,
            timeout=timeout_s,
            consolidation=zenoh.ConsolidationMode.NONE,
        )
        for r in replies:
            if r.ok is None:
                continue
            answer = r.ok.payload.to_bytes()
            if self._keys is not None and not (
                rig_id in self._keys
                and genuine(
                    self._keys[rig_id], key, answer, _attached(r.ok), reply_context(body, nonce)
                )
            ):
                self._refuse(key, "reply not signed by the rig's controller")
                continue
            reply = wire.parse(Reply, answer)
            if NO_REPLY in reply.data:  # the rig's answer is an answer, whatever it says
                data = {k: v for k, v in reply.data.items() if k != NO_REPLY}
                reply = reply.model_copy(update={"data": data})
            return reply
        return no_reply(rig_id, timeout_s)

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the heartbeat and the worker and close the session, waiting at most about
        ``timeout_s`` for each (Zenoh's close waits for its own threads, which a loaded machine
        can hold up)."""
        self._stop.set()
        self._work.put(None)
        for t in self._threads:
            t.join(timeout_s)
        if self._heartbeat is not None:
            self._heartbeat.close(timeout_s)
        closer = threading.Thread(target=self.session.close, name="zenoh-close", daemon=True)
        closer.start()
        closer.join(timeout_s)


class RigClient:
    """One rig as a round driver sees it (``jumbo round``, the tests, the link bench): its latest
    state, every event in arrival order, commands, and a supervision heartbeat once started; a
    thin view of a :class:`RigHub` of one rig."""

    def __init__(
        self,
        rig_id: str,
        config: ZenohConfig,
        command_key: bytes | None = None,
        supervision_period_s: float = 0.1,
        heartbeat_process: bool = False,
    ) -> None:
        """``command_key``: the master key (the rig's own is derived from it);
        ``heartbeat_process``: as the server's hub does (:class:`RigHub`)."""
        self.rig_id = rig_id
        self.events: list[wire.Event] = []
        self._lock = threading.Lock()
        self.hub = RigHub(
            (rig_id,),
            config,
            self._on_event,
            supervision_period_s=supervision_period_s,
            command_key=command_key,
            supervise=False,
            heartbeat_process=heartbeat_process,
        )

    @property
    def state(self) -> wire.State | None:
        """The latest state, however old."""
        return self.hub.states.get(self.rig_id)

    def _on_event(self, ev: wire.Event) -> None:
        with self._lock:
            self.events.append(ev)

    def events_of(self, kind: str) -> list[wire.Event]:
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
