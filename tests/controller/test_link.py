"""The controller's side of the rig link over real Zenoh on loopback (controller/link.py)."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from controller import wire
from controller.link import Command, RigLink, ZenohConfig
from controller.localhost import free_port, wait_port
from server.link import RigClient
from tests.conftest import short_plan

HOLES = [
    wire.HoleIn(id=h.id, collar=tuple(h.collar), toe=tuple(h.toe)).model_dump()  # type: ignore[arg-type]
    for h in short_plan(2).holes
]


@contextlib.contextmanager
def _linked(prepare: Callable[[str, wire.Msg], Any]) -> Iterator[tuple[RigClient, list[Command]]]:
    """A rig link with ``prepare``, a control loop as the node's (it takes the queued commands,
    in ``taken``, and answers each ok) on a thread named ``control-loop``, and a client."""
    port = free_port()
    link = RigLink(
        "r1",
        ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)),
        lambda: {},
        lambda m: {},
        prepare=prepare,
    )
    taken: list[Command] = []
    stop = threading.Event()

    def control_loop() -> None:
        while not stop.is_set():
            for cmd in link.take_commands():
                taken.append(cmd)
                cmd.answer(wire.Reply(ok=True))
            time.sleep(0.005)

    loop = threading.Thread(target=control_loop, name="control-loop")
    loop.start()
    client = None
    try:
        assert wait_port(port, 10)
        client = RigClient("r1", ZenohConfig(connect=(f"tcp/127.0.0.1:{port}",)))
        assert client.wait_online(10)
        yield client, taken
    finally:
        stop.set()
        loop.join(5)
        if client is not None:
            client.close()
        link.close()


def test_a_command_is_prepared_in_the_zenoh_thread_before_the_loop_takes_it() -> None:
    """What ``prepare`` works out for a command (a start's prediction) comes with it to the
    control loop's thread, worked out before it was queued, not by that thread. The e-stop is
    not prepared."""
    prepared_in: list[tuple[str, str]] = []

    def prepare(verb: str, msg: wire.Msg) -> str:
        prepared_in.append((verb, threading.current_thread().name))
        return f"prepared {verb}"

    with _linked(prepare) as (client, taken):
        assert client.command("start", {"round_id": "R1", "holes": HOLES}).ok
        assert client.command("estop", {}).ok
    assert [(c.verb, c.prepared) for c in taken] == [
        ("start", "prepared start"),
        ("estop", None),  # the e-stop is queued as it comes: nothing to work out, no wait
    ]
    assert [v for v, _ in prepared_in] == ["start"]
    assert all(name != "control-loop" for _, name in prepared_in)


def test_a_command_after_a_start_being_priced_waits_behind_it_but_the_estop_does_not() -> None:
    """A start priced for 0.6 s; a pause sent 0.2 s after it is queued after the start (the
    round it pauses is then known), while an e-stop sent then is queued at once."""

    def prepare(verb: str, msg: wire.Msg) -> None:
        if verb == "start":
            time.sleep(0.6)

    with _linked(prepare) as (c, taken):
        starting = threading.Thread(
            target=lambda: c.command("start", {"round_id": "R1", "holes": HOLES})
        )
        starting.start()
        time.sleep(0.2)
        pausing = threading.Thread(target=lambda: c.command("pause", {"round_id": "R1"}))
        pausing.start()
        time.sleep(0.1)
        t0 = time.monotonic()
        assert c.command("estop", {}).ok
        estop_s = time.monotonic() - t0
        starting.join(10)
        pausing.join(10)
    verbs = [cmd.verb for cmd in taken]
    assert verbs == ["estop", "start", "pause"], verbs
    assert estop_s < 0.2, estop_s  # answered while the start was still being priced
