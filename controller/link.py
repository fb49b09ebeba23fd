"""The rig's Zenoh link: the one module of the controller that imports zenoh.

Zenoh calls back on its own threads; callbacks only parse a message and hand it to the control
loop through a queue (:meth:`RigLink.take_commands`), then wait for the loop's reply, so the
control loop never waits on the network. ``describe`` and ``check`` are answered in the callback
(pure computations on the immutable rig model). Telemetry goes out latest-wins; events go out
reliable with congestion control Block.
"""

from __future__ import annotations

import json
import queue
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import zenoh

from controller import wire
from controller.msgauth import reply_context, tag
from controller.wire import Reply, SchemaError

HEARTBEAT_GAP_LOGGED_S = 0.25
"""A gap between heartbeats worth a line in the log (half the rig's usual 0.5 s timeout)."""


def heartbeat_gap(prev_rx_s: float | None, prev_seq: int, rx_s: float, seq: int) -> str | None:
    """Why a heartbeat came ``rx_s − prev_rx_s`` after the last one, when that is over
    ``HEARTBEAT_GAP_LOGGED_S``: beats missed (``seq − prev_seq − 1 > 0``: the supervisor stopped
    sending, or the link dropped them) or none missed (they were sent and came late: this
    process or the link was slow). ``None`` for a gap within it, or the first beat."""
    if prev_rx_s is None or rx_s - prev_rx_s <= HEARTBEAT_GAP_LOGGED_S:
        return None
    gap_s, missed = rx_s - prev_rx_s, seq - prev_seq - 1
    if missed > 0:
        why = f"{missed} missed: the supervisor stopped sending or the link dropped them"
    elif missed == 0:
        why = (
            "none missed: sent late (the supervisor's log says 'heartbeat … late') or came late"
            " (this process or the link was slow)"
        )
    else:
        why = "a new supervisor (its count restarted)"
    return f"supervisor heartbeat {gap_s:.2f} s after the last (seq {prev_seq} to {seq}): {why}"


@dataclass(frozen=True)
class ZenohConfig:
    """Peer mode, explicit endpoints, no multicast scouting. A session listens only on the
    ``listen`` endpoints given (none by default, never Zenoh's own default of every interface),
    so nothing of the system is reachable from another host unless configured."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    lease_ms: int = 1000
    multicast_scouting: bool = False
    user: str | None = None
    password: str | None = None
    """Credentials this session presents (zenoh user/password authentication)."""
    dictionary_file: str | None = None
    """``user:password`` lines this session accepts from peers that connect to it; with one
    set, a peer without valid credentials cannot open a session."""
    access_control: dict[str, Any] | None = None
    """Zenoh ``access_control`` (:mod:`controller.zenoh_access`): what each identity may do."""
    tls_ca: str | None = None
    """For ``tls/`` endpoints: the authority the router's certificate must be signed by."""
    tls_certificate: str | None = None
    tls_private_key: str | None = None
    """For ``tls/`` listeners (the router): its certificate and key (server/zenoh_tls.py)."""

    def to_zenoh(self) -> zenoh.Config:
        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        c.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        c.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        if self.connect:
            c.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        c.insert_json5("transport/link/tx/lease", str(self.lease_ms))
        if self.user is not None:
            c.insert_json5("transport/auth/usrpwd/user", json.dumps(self.user))
            c.insert_json5("transport/auth/usrpwd/password", json.dumps(self.password or ""))
        if self.dictionary_file is not None:
            c.insert_json5(
                "transport/auth/usrpwd/dictionary_file", json.dumps(self.dictionary_file)
            )
        if self.access_control is not None:
            c.insert_json5("access_control", json.dumps(self.access_control))
        for leaf, path in (
            ("root_ca_certificate", self.tls_ca),
            ("listen_certificate", self.tls_certificate),
            ("listen_private_key", self.tls_private_key),
        ):
            if path is not None:
                c.insert_json5(f"transport/link/tls/{leaf}", json.dumps(path))
        return c

    def describe(self) -> str:
        """Where this session listens and what it connects to, for the process log."""
        listen = ", ".join(self.listen) or "nothing (connects out only)"
        connect = ", ".join(self.connect) or "nothing"
        auth = f"as {self.user}" if self.user else "without credentials"
        if self.dictionary_file:
            auth += "; accepts only the users of " + self.dictionary_file
        if self.access_control is not None:
            auth += "; access control on (default deny)"
        if self.tls_ca:
            auth += f"; TLS checked against {self.tls_ca}"
        return f"zenoh {self.mode}: listens on {listen}; connects to {connect}; {auth}"


def open_session(config: ZenohConfig, who: str) -> zenoh.Session:
    """``zenoh.open`` with the endpoints logged on stderr (a field engineer's first question)."""
    print(f"jumbo {who}: {config.describe()}", file=sys.stderr, flush=True)
    return zenoh.open(config.to_zenoh())


def rig_key(rig_id: str, leaf: str) -> str:
    return f"jumbo/rig/{rig_id}/{leaf}"


@dataclass
class Command:
    verb: str
    msg: Any
    prepared: Any = None
    """What the node worked out for it before it was queued (``prepare``: in the Zenoh thread,
    not the control loop's), or ``None``."""
    done: threading.Event = field(default_factory=threading.Event)
    reply: Reply | None = None

    def answer(self, reply: Reply) -> None:
        self.reply = reply
        self.done.set()


class RigLink:
    """Controller side: publishers, queryables, liveliness, supervision heartbeat."""

    REPLY_TIMEOUT_S = 2.0

    HISTORY = 20_000
    """Events kept in memory for a supervisor that missed them (a round is a few hundred)."""

    def __init__(
        self,
        rig_id: str,
        config: ZenohConfig,
        describe: Any,
        check: Any,
        signing_key: bytes | None = None,
        prepare: Any = None,
    ) -> None:
        self.rig_id = rig_id
        self._key = signing_key
        """The command key: with it every state, event and reply is signed (controller/msgauth.py)."""
        self._history: deque[wire.Event] = deque(maxlen=self.HISTORY)
        self._history_lock = threading.Lock()
        self.session = open_session(config, f"controller {rig_id}")
        self._commands: queue.Queue[Command] = queue.Queue()
        self._describe, self._check = describe, check
        self._prepare = prepare
        self._preparing = threading.Lock()
        """``prepare(verb, msg)``: work a command needs that must not hold up a cycle, done here,
        in the Zenoh thread, before it is queued (``None``: none)."""
        self.last_heartbeat_s: float | None = None
        self._last_seq = -1
        self._state_pub = self.session.declare_publisher(rig_key(rig_id, "state"))
        self._event_pub = self.session.declare_publisher(
            rig_key(rig_id, "event"),
            reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self._queryables = [
            self.session.declare_queryable(rig_key(rig_id, f"cmd/{verb}"), self._handler(verb))
            for verb in wire.VERBS
        ]
        self._hb_sub = self.session.declare_subscriber(
            rig_key(rig_id, "supervisor"), self._on_heartbeat
        )
        self._token = self.session.liveliness().declare_token(rig_key(rig_id, "alive"))

    def _on_heartbeat(self, sample: zenoh.Sample) -> None:
        try:
            beat = wire.parse(wire.Heartbeat, sample.payload.to_bytes())
        except SchemaError:
            return
        now = time.monotonic()
        note = heartbeat_gap(self.last_heartbeat_s, self._last_seq, now, beat.seq)
        self.last_heartbeat_s, self._last_seq = now, beat.seq
        if note:
            print(f"jumbo controller {self.rig_id}: {note}", file=sys.stderr, flush=True)

    def _handler(self, verb: str):  # type: ignore[no-untyped-def]
        model = wire.COMMANDS[verb]

        def on_query(query: zenoh.Query) -> None:
            raw = query.payload.to_bytes() if query.payload is not None else b"{}"
            try:
                msg: Any = wire.parse(model, raw)
                if verb == "describe":
                    reply = Reply(ok=True, data=self._describe())
                elif verb == "check":
                    reply = Reply(ok=True, data=self._check(msg))
                elif verb == "events":
                    reply = Reply(ok=True, data=self._events_since(msg))
                else:
                    cmd = self._queue(verb, msg)
                    if cmd.done.wait(self.REPLY_TIMEOUT_S) and cmd.reply is not None:
                        reply = cmd.reply
                    else:
                        reply = Reply(ok=False, reason="the control loop did not answer in time")
            except SchemaError as exc:
                reply = Reply(ok=False, reason=f"refused: {exc}")
            except Exception as exc:  # a bad request must never kill the link
                reply = Reply(ok=False, reason=f"error: {type(exc).__name__}: {exc}")
            body = wire.dump(reply)
            key = str(query.key_expr)
            att = query.attachment
            nonce = att.to_bytes() if att is not None else b""
            signed = (
                None if self._key is None else tag(self._key, key, body, reply_context(raw, nonce))
            )
            query.reply(key, body, attachment=signed)

        return on_query

    def _queue(self, verb: str, msg: Any) -> Command:
        """The command, prepared (``prepare``), queued for the control loop. One at a time, so
        that an abort or a pause sent after a start is not taken before it while the start is
        priced; the e-stop alone waits for no other."""
        if verb == "estop":
            cmd = Command(verb, msg)
            self._commands.put(cmd)
            return cmd
        with self._preparing:
            cmd = Command(verb, msg, self._prepare(verb, msg) if self._prepare else None)
            self._commands.put(cmd)
        return cmd

    def take_commands(self) -> list[Command]:
        out = []
        while True:
            try:
                out.append(self._commands.get_nowait())
            except queue.Empty:
                return out

    def _signed(self, leaf: str, body: bytes) -> bytes | None:
        return None if self._key is None else tag(self._key, rig_key(self.rig_id, leaf), body)

    def publish_state(self, state: wire.State) -> None:
        body = wire.dump(state)
        self._state_pub.put(body, attachment=self._signed("state", body))

    def publish_event(self, event: wire.Event) -> None:
        with self._history_lock:
            self._history.append(event)
        body = wire.dump(event)
        self._event_pub.put(body, attachment=self._signed("event", body))

    def _events_since(self, msg: wire.EventsCmd) -> dict[str, Any]:
        with self._history_lock:
            history = list(self._history)
        boot = history[-1].boot if history else ""
        after = msg.after_seq if msg.boot == boot else 0
        out = tuple(e for e in history if e.seq > after)[: msg.limit]
        return wire.EventsReply(boot=boot, events=out).model_dump(mode="json")

    def close(self) -> None:
        self._token.undeclare()
        self.session.close()
