"""The server's heartbeat process (server/heartbeat.py) on a real Zenoh session: it beats while
told, stops when told, beats on through a held server and ends with its server, killed too."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator

import pytest
import zenoh

from controller import wire
from controller.link import ZenohConfig
from controller.localhost import free_port
from server.heartbeat import PULSE_TOLERANCE_S, RESTART_EVERY_S, START_TIMEOUT_S, Heartbeat
from tests.conftest import alive


class Rig:
    """A rig's side of the heartbeat: a listening session that counts the beats."""

    def __init__(self) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.session = zenoh.open(ZenohConfig(listen=(self.endpoint,)).to_zenoh())
        self.beats: list[tuple[float, int]] = []
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber("jumbo/rig/r1/supervisor", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        beat = wire.parse(wire.Heartbeat, sample.payload.to_bytes())
        with self._lock:
            self.beats.append((time.monotonic(), beat.seq))

    def since(self, t0: float) -> list[int]:
        with self._lock:
            return [seq for t, seq in self.beats if t >= t0]


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    try:
        yield r
    finally:
        r._sub.undeclare()
        r.session.close()


def test_it_beats_while_told_and_stops_at_once_when_told_not_to(rig: Rig) -> None:
    on = threading.Event()
    hb = Heartbeat(("r1",), ZenohConfig(connect=(rig.endpoint,)), 0.1, on)
    try:
        time.sleep(1.0)
        assert rig.since(0.0) == [], "no beat before the server says it supervises"
        on.set()
        hb.pulse()
        t0 = time.monotonic()
        time.sleep(1.05)
        beats = rig.since(t0)
        # every 0.1 s; at least 5, as a loaded machine may hold the process 0.3 s (see below)
        assert 5 <= len(beats) <= 12, beats
        assert beats == list(range(beats[0], beats[0] + len(beats))), beats  # none missed
        on.clear()
        hb.pulse()
        time.sleep(0.15)  # the beat under way may still arrive
        t1 = time.monotonic()
        time.sleep(0.6)
        assert rig.since(t1) == []
    finally:
        hb.close()
    assert hb.proc.returncode == 0


def test_it_beats_on_through_a_held_server_but_not_past_its_tolerance(rig: Rig) -> None:
    """The server's last pulse (no more come: a server held, or wedged): beats go on for
    ``PULSE_TOLERANCE_S``, then stop, so a wedged server's rigs pause."""
    on = threading.Event()
    hb = Heartbeat(("r1",), ZenohConfig(connect=(rig.endpoint,)), 0.1, on)
    try:
        on.set()
        hb.pulse()
        t0 = time.monotonic()
        # a held second and more: the beats go on, none missed. Waited for, not counted in a
        # fixed window: CI's loaded machine once held the process 0.31 s (it logged it), which
        # is a late beat, not a stopped one
        while not rig.beats or rig.beats[-1][0] < t0 + 1.0:
            assert time.monotonic() < t0 + PULSE_TOLERANCE_S - 0.3, rig.since(t0)
            time.sleep(0.02)
        held = rig.since(t0)
        assert len(held) >= 5 and held == list(range(held[0], held[0] + len(held))), held
        time.sleep(PULSE_TOLERANCE_S)
        t1 = time.monotonic()
        time.sleep(0.5)
        assert rig.since(t1) == []
    finally:
        hb.close()


def test_a_heartbeat_process_that_died_is_started_again(rig: Rig) -> None:
    """Killed (the OOM killer, say): the beats stop, so the rigs pause; the server's next pulse
    after ``RESTART_EVERY_S`` starts it again, and the beats come back."""
    on = threading.Event()
    hb = Heartbeat(("r1",), ZenohConfig(connect=(rig.endpoint,)), 0.1, on)
    stop = threading.Event()

    def pulses() -> None:
        while not stop.is_set():
            on.set()
            hb.pulse()
            time.sleep(0.1)

    t = threading.Thread(target=pulses)
    t.start()
    try:
        time.sleep(0.5)
        first = hb.proc
        first.kill()
        first.wait(5)
        time.sleep(0.3)
        t_dead = time.monotonic()
        time.sleep(1.0)
        assert rig.since(t_dead) == [], "beats from a killed process"
        end = time.monotonic() + RESTART_EVERY_S + START_TIMEOUT_S
        while not rig.since(time.monotonic() - 0.3):
            assert time.monotonic() < end, "the heartbeat did not come back"
            time.sleep(0.1)
        assert hb.proc is not first and hb.restarts == 1
    finally:
        stop.set()
        t.join()
        hb.close()


PARENT = textwrap.dedent(
    """
    import sys, threading, time
    from controller.link import ZenohConfig
    from server.heartbeat import Heartbeat
    on = threading.Event()
    on.set()
    hb = Heartbeat(("r1",), ZenohConfig(connect=(sys.argv[1],)), 0.1, on)
    print(hb.proc.pid, flush=True)
    while True:
        hb.pulse()
        time.sleep(0.1)
    """
)


def test_a_killed_server_takes_its_heartbeat_with_it(rig: Rig) -> None:
    """SIGKILL of the server: no close, no signal handler. The kernel closes the pipe; the
    heartbeat process sees its end and ends, and the beats stop at once."""
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, rig.endpoint],
        stdout=subprocess.PIPE,
        text=True,
        cwd=os.getcwd(),
    )
    assert parent.stdout is not None
    beater = int(parent.stdout.readline())
    end = time.monotonic() + 20
    while not rig.since(0.0):
        assert time.monotonic() < end, "no beat from the parent's heartbeat process"
        time.sleep(0.05)
    parent.send_signal(signal.SIGKILL)
    parent.wait(10)
    end = time.monotonic() + 5
    while alive(beater):
        assert time.monotonic() < end, "the heartbeat process outlived its killed server"
        time.sleep(0.05)
    t1 = time.monotonic()
    time.sleep(0.4)
    assert rig.since(t1) == []
    parent.stdout.close()
