"""The rig side as separate processes over real transports: a CAN hub (python-can-remote on
loopback), the simulated rig and the controller, driven over Zenoh. Real time (1×): each test
takes seconds to a minute."""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from controller.link import ZenohConfig
from controller.plans import dump_plan
from jumbo.processes import RigProcesses
from server.link import RigClient
from tests.conftest import alive, children_of, short_plan

# a whole rig as real-time processes: one such test at a time (tests/conftest.py)
pytestmark = pytest.mark.realtime

PLAN = short_plan(2, 0.5)
HOLES = [{"id": h.id, "collar": h.collar, "toe": h.toe} for h in PLAN.holes]


@pytest.fixture
def rig(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[tuple[RigProcesses, RigClient]]:
    """The rig's processes and a supervisor; its heartbeat from its thread, or with the
    parameter ``"process"`` from a process of its own, as the server's (server/heartbeat.py)."""
    (tmp_path / "plan.json").write_text(dump_plan(PLAN, "json"))
    # unsigned commands and no identities: this file tests the rig side, not the command plane
    rp = RigProcesses(tmp_path / "plan.json", tmp_path, insecure=True)
    rp.start_all()
    client = RigClient(
        "r1",
        ZenohConfig(connect=(rp.zenoh_endpoint,)),
        heartbeat_process=getattr(request, "param", "thread") == "process",
    )
    try:
        assert client.wait_online(30), (tmp_path / "controller.log").read_text()
        client.start_heartbeat()
        _wait(  # the controller refuses a start until it has heard our heartbeat
            lambda: (
                client.state is not None and client.state.machine_ok and client.state.supervised
            ),
            30,
            "the machine's CAN feedback and our heartbeat seen",
            rp,
        )
        yield rp, client
    finally:
        client.close()
        rp.stop()


def _wait(  # type: ignore[no-untyped-def]
    cond, timeout_s: float, what: str, rp: RigProcesses, client: RigClient | None = None
) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            log = rp.workdir / "controller.log"
            tail = log.read_text(errors="replace").splitlines()[-15:] if log.exists() else []
            raise AssertionError(
                f"timed out waiting for {what}; {rp.dead() or 'all processes alive'};"
                f" last state {client.state if client else None}; the controller's log ends:\n"
                + "\n".join(tail)
            )
        time.sleep(0.1)


def _phase(client: RigClient) -> str | None:
    return client.state.phase if client.state else None


def _assert_scheduling_as_logged(rp: RigProcesses) -> None:
    """The loop thread of each rig-side process (its main thread) runs at what its log says."""
    for name, child in rp.children.items():
        log = (rp.workdir / f"{name}.log").read_text()
        line = next(
            ln
            for ln in log.splitlines()
            if ln.startswith(f"jumbo {name}: ") and ("SCHED_FIFO" in ln or "real-time" in ln)
        )
        got = (os.sched_getscheduler(child.pid), os.sched_getparam(child.pid).sched_priority)
        if "SCHED_FIFO priority 50" in line:
            assert got == (os.SCHED_FIFO, 50), (name, got)
        else:  # a machine that refuses real-time scheduling: it says so and runs on
            assert line.startswith(f"jumbo {name}: warning: real-time scheduling refused"), line
            assert got == (os.SCHED_OTHER, 0), (name, got)


def test_round_through_three_processes(rig: tuple[RigProcesses, RigClient]) -> None:
    rp, client = rig
    _assert_scheduling_as_logged(rp)
    assert "CAN feedback timeout 250 ms" in (rp.workdir / "controller.log").read_text()
    desc = client.command("describe")
    assert desc.ok and desc.data["rig_id"] == "r1" and "<robot" in desc.data["urdf"]
    far = {"id": "far", "collar": (30.0, 0.0, 2.0), "toe": (34.0, 0.0, 2.0)}
    chk = client.command("check", {"holes": [*HOLES, far]})
    assert chk.ok, chk.reason
    h1, h2, h3 = chk.data["holes"]
    assert h1["reachable"] and h2["reachable"] and not h3["reachable"] and h3["reason"]
    assert h1["move_s"] > h2["move_s"] > 0 and h3["move_s"] is None  # from parked, then a step
    assert chk.data["move_total_s"] == pytest.approx(h1["move_s"] + h2["move_s"])
    first = client.command("start", {"round_id": "R1", "holes": HOLES})
    assert first.ok, first.reason
    again = client.command(
        "start", {"round_id": "R1", "holes": HOLES}
    )  # a start repeated after a lost reply
    assert again.ok and again.reason == "already started"
    other = client.command("start", {"round_id": "R2", "holes": HOLES})
    assert not other.ok and "round R1 is running" in other.reason
    bad = client.command("pause", raw=b'{"v": 9, "round_id": "R1"}')
    assert not bad.ok and "version 9 is not supported" in bad.reason
    bad = client.command("start", raw=b"\xff\x00garbage")
    assert not bad.ok and bad.reason.startswith("refused: StartCmd: not JSON")
    wrong = client.command("abort", {"round_id": "R9"})
    assert not wrong.ok and "no round 'R9' on rig r1" in wrong.reason
    _wait(lambda: client.events_of("round_finished"), 150, "the round to finish", rp)
    assert rp.dead() is None
    assert len(client.events_of("round_started")) == 1
    assert [e.data["hole"] for e in client.events_of("hole_drilled")] == ["1", "2"]
    survey = json.loads(rp.as_drilled.read_text())
    assert [h["id"] for h in survey["holes"]] == ["1", "2"]
    # the state is published at 20 Hz, the event at once: the next state says DONE
    _wait(lambda: _phase(client) == "DONE", 2, "the state after the end", rp, client)
    st = client.state
    assert st is not None and st.drilled == ("1", "2") and st.supervised


def test_kill_9_mid_hole_restart_never_drills_a_finished_hole_again(
    rig: tuple[RigProcesses, RigClient],
) -> None:
    rp, client = rig
    assert client.command("start", {"round_id": "R1", "holes": HOLES}).ok
    _wait(
        lambda: _phase(client) == "DRILL" and client.state is not None and client.state.hole == "2",
        120,
        "hole 2 drilling",
        rp,
        client,
    )
    rp.kill("controller")  # SIGKILL in the middle of hole 2
    _wait(lambda: not client.online(), 5, "the controller's liveliness token to go", rp)
    rp.start_controller()
    _wait(
        lambda: (
            client.state is not None
            and client.state.phase == "PAUSED"
            and client.state.drilled == ("1",)
        ),
        30,
        "the restarted controller to come back paused with hole 1 done",
        rp,
    )
    time.sleep(1.0)
    assert _phase(client) == "PAUSED"  # it waits for an explicit resume
    assert client.command("resume", {"round_id": "R1"}).ok
    _wait(lambda: _phase(client) == "DONE", 150, "the round to finish after the restart", rp)
    assert client.state is not None and client.state.drilled == ("1", "2")
    survey = json.loads(rp.as_drilled.read_text())
    assert [h["id"] for h in survey["holes"]] == [
        "1",
        "2",
    ]  # hole 1 once; hole 2 re-entered, not a third hole
    assert all(h["toe"] for h in survey["holes"])


@pytest.mark.parametrize("rig", ["thread", "process"], indirect=True)
def test_lost_supervision_pauses_until_an_explicit_resume(
    rig: tuple[RigProcesses, RigClient],
) -> None:
    rp, client = rig
    assert client.command("start", {"round_id": "R1", "holes": HOLES}).ok
    _wait(lambda: _phase(client) == "MOVE", 30, "the move", rp)
    client.stop_heartbeat()
    t0 = time.monotonic()
    _wait(lambda: _phase(client) == "PAUSED", 3, "the pause", rp)
    assert time.monotonic() - t0 < 1.5
    assert client.state is not None and client.state.faults == (
        "lost supervision: no heartbeat for 0.5 s",
    )
    assert all(v == 0 for v in client.state.valves)
    client.start_heartbeat()
    time.sleep(1.5)
    assert _phase(client) == "PAUSED"
    assert client.command("resume", {"round_id": "R1"}).ok
    _wait(lambda: _phase(client) in ("MOVE", "APPROACH"), 5, "the resumed round", rp)
    assert client.command("abort", {"round_id": "R1"}).ok
    _wait(lambda: _phase(client) == "ABORTED", 5, "the abort", rp)


def _hold_the_gil(seconds: float) -> None:
    """This process held as a loaded machine holds a server: one thread keeps the GIL (the
    switch interval longer than the hold, so no other thread of this process runs)."""
    interval = sys.getswitchinterval()
    sys.setswitchinterval(seconds + 5)
    try:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pass
    finally:
        sys.setswitchinterval(interval)


@pytest.mark.parametrize("rig", ["process", "thread"], indirect=True)
def test_a_supervisor_held_for_a_second_does_not_pause_the_round(
    rig: tuple[RigProcesses, RigClient], request: pytest.FixtureRequest
) -> None:
    """The server's heartbeat comes from a process of its own (server/heartbeat.py): the
    supervisor's process held 1.2 s (its GIL kept by one thread: the mid-round stall seen under
    load, four times longer) and the round goes on. With the heartbeat from the held process's
    own thread (``jumbo round``'s) the same hold pauses it: the hold is real. (Held beyond
    ``PULSE_TOLERANCE_S`` the process stops too: tests/server/test_heartbeat.py.)"""
    rp, client = rig
    assert client.command("start", {"round_id": "R1", "holes": HOLES}).ok
    _wait(lambda: _phase(client) == "MOVE", 30, "the move", rp)
    _hold_the_gil(1.2)
    time.sleep(1.0)  # the rig's states and events of the held second arrive
    lost = client.events_of("supervision_lost")
    if request.node.callspec.params["rig"] == "thread":
        assert lost, "a thread's heartbeat held 1.2 s and the rig did not notice"
        _wait(lambda: _phase(client) == "PAUSED", 5, "the pause", rp)
    else:
        assert lost == [], (rp.workdir / "controller.log").read_text()
        assert _phase(client) not in ("PAUSED", "FAULT", "ESTOP"), client.state
    assert client.command("abort", {"round_id": "R1"}).ok
    _wait(lambda: _phase(client) == "ABORTED", 5, "the abort", rp)


def test_can_hub_gone_is_a_fault_stop_reported_on_zenoh(
    rig: tuple[RigProcesses, RigClient],
) -> None:
    rp, client = rig
    assert client.command("start", {"round_id": "R1", "holes": HOLES}).ok
    _wait(lambda: _phase(client) == "MOVE", 30, "the move", rp)
    rp.kill("hub")
    t0 = time.monotonic()
    _wait(lambda: _phase(client) == "FAULT", 3, "the fault", rp, client)
    assert time.monotonic() - t0 < 1.0
    assert client.state is not None and client.state.faults[0].startswith(
        "lost CAN feedback: CAN bus down"
    )
    assert all(v == 0 for v in client.state.valves)
    # the fault event comes on its own key: no order with the state is promised
    _wait(lambda: bool(client.events_of("fault")), 2, "the fault event", rp, client)


def _jumbo_round(tmp_path: Path):  # type: ignore[no-untyped-def]
    import signal
    import subprocess
    import sys

    plan = tmp_path / "short.json"
    plan.write_text(dump_plan(PLAN, "json"))
    work = tmp_path / "work"
    proc = subprocess.Popen(
        [sys.executable, "-m", "jumbo", "round", str(plan), "--workdir", str(work)],
        cwd=Path(__file__).resolve().parents[2],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # Ctrl-C as from a terminal: a test run started in the background of a shell without
        # job control inherits SIGINT ignored, and so would this process (then, as under
        # nohup, it rightly goes on)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    journal = work / "r1.journal"
    end = time.monotonic() + 60
    while not (journal.exists() and "round_started" in journal.read_text()):
        assert time.monotonic() < end and proc.poll() is None, (
            proc.stderr.read() if proc.poll() is not None else "no start"
        )
        time.sleep(0.2)
    return proc, work


def test_jumbo_round_stops_every_child_on_ctrl_c(tmp_path: Path) -> None:
    import signal

    proc, _ = _jumbo_round(tmp_path)
    kids = children_of(proc.pid)
    # each by its own package (a rig's controller needs neither server nor simulator)
    assert sorted(a.split(" -m ")[1].split()[:2] for _, a in kids) == [
        ["controller", "controller"],
        ["sim", "hub"],
        ["sim", "sim"],
    ]
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and "interrupted; every process stopped" in err, err[-6000:]
    assert all(not alive(pid) for pid, _ in kids)


def test_jumbo_round_stops_the_others_when_one_dies(tmp_path: Path) -> None:
    import os
    import signal

    proc, _ = _jumbo_round(tmp_path)
    kids = children_of(proc.pid)
    sim_pid = next(pid for pid, args in kids if "-m sim sim" in args)
    os.kill(sim_pid, signal.SIGKILL)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "sim exited with -9; the other processes were stopped" in err
    assert all(not alive(pid) for pid, _ in kids)


def test_children_do_not_outlive_a_killed_jumbo_round(tmp_path: Path) -> None:
    import os
    import signal

    proc, _ = _jumbo_round(tmp_path)
    kids = children_of(proc.pid)
    assert len(kids) == 3
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    end = time.monotonic() + 10
    while any(alive(pid) for pid, _ in kids) and time.monotonic() < end:
        time.sleep(0.1)
    assert [args for pid, args in kids if alive(pid)] == []


def test_the_simulated_rocks_penetration_is_the_rate_the_controller_predicts_with(
    tmp_path: Path,
) -> None:
    """``jumbo up --penetration 0.5`` (soft rock, a demo): the controller predicts the round
    with the rock's rate, as a site knows its own rock, and says so in its description (the
    server's prediction at approval uses that); it predicted hard rock's, some 4x too long."""
    (tmp_path / "plan.json").write_text(dump_plan(PLAN, "json"))
    rp = RigProcesses(tmp_path / "plan.json", tmp_path, insecure=True, penetration_m_s=0.5)
    rp.start_all()
    client = RigClient("r1", ZenohConfig(connect=(rp.zenoh_endpoint,)))
    try:
        assert client.wait_online(30), (tmp_path / "controller.log").read_text()
        desc = client.command("describe")
        assert desc.ok, desc.reason
        assert desc.data["rig"]["control"]["expected_penetration_m_s"] == 0.5
    finally:
        client.close()
        rp.stop()
