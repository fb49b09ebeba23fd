"""Shared fixtures: the packaged rig, the paper's plans, and Hypothesis profiles."""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from controller.rig_model import RigModel, load_rig
from sim.params import SimParams, load_params

pytest_plugins = ["tests.scheduling"]

ROOT = Path(__file__).resolve().parent.parent
PLANS = ROOT / "plans"

settings.register_profile(
    "ci", max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", max_examples=100, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))


@pytest.fixture(autouse=True)
def _one_rig_at_a_time(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[None]:
    """A ``realtime`` test (a whole rig as processes: hub, simulator, controller at SCHED_FIFO,
    often a server and Chromium) holds an exclusive lock shared by every xdist worker, so such
    tests run one at a time. Two rigs on a two-core machine starve the server's supervision
    heartbeat and the browser, and the rig holds, as it should: that would measure the machine,
    not the code. The other worker runs CPU-bound tests meanwhile, which the SCHED_FIFO loops
    pre-empt. ``make test`` (``--dist loadgroup``) sends every realtime test to one worker
    (``tests/scheduling.py``), so no worker sits waiting here for the other's; a wait of over
    a second warns. Under xdist the lock's folder is the session's own; outside xdist it is
    ``/tmp/pytest-of-$USER`` itself, so every such pytest session of the user takes its turn with
    it: two checkouts' system tests at once would starve each other the same way."""
    if request.node.get_closest_marker("realtime") is None:
        _nice(BESIDE_NICE if os.geteuid() == 0 else 0)  # only where it can be undone
        yield
        return
    lock = tmp_path_factory.getbasetemp().parent / "realtime.lock"  # the workers' common parent
    with lock.open("w") as f:
        t0 = time.monotonic()
        fcntl.flock(f, fcntl.LOCK_EX)
        waited_s = time.monotonic() - t0
        if waited_s > 1.0:
            warnings.warn(
                f"{request.node.nodeid} waited {waited_s:.0f} s for another realtime test: of "
                "this session's other worker (run them as one group: pytest -n 2 --dist "
                "loadgroup, as make test does), or of another session run without xdist",
                stacklevel=1,
            )
        _nice(0)
        yield


BESIDE_NICE = 10
"""The niceness of a worker running an ordinary test: the rig processes' threads that are not
real-time (Zenoh's runtime, the in-test server's), and the realtime test's own worker, then get
most of the CPU the other worker would take (a 250 ms CAN stall and a 0.5 s heartbeat gap were
seen beside CPU-bound tests). As root only: going back to 0 needs the privilege."""


def _nice(level: int) -> None:
    """This thread's (and so the children it starts) niceness, if the kernel allows."""
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, level)


def _children() -> dict[int, list[str]]:
    """This process's live children (not zombies): pid → argv."""
    me, out = os.getpid(), {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
            state, ppid = text.rsplit(")", 1)[1].split()[:2]
            if int(ppid) == me and state != "Z":
                argv = (stat.parent / "cmdline").read_bytes().decode().split("\0")
                out[int(stat.parent.name)] = argv
        except (OSError, ValueError, IndexError):
            continue  # it ended while we looked
    return out


def _kept(argv: list[str]) -> bool:
    """Children that outlive a test by design, known by what they run (not by an argument that
    could be a test's path): the server's upload-parser pool and multiprocessing's resource
    tracker (module-global, as in a real server), and the session's PostgreSQL."""
    if argv and Path(argv[0]).name == "postgres":
        return True
    if "-c" not in argv[1:4]:  # python [-B] [-s] -c CODE
        return False
    code = argv.index("-c") + 1
    return code < len(argv) and argv[code].startswith("from multiprocessing.")


def _open_virtual_buses() -> dict[str, int]:
    from can.interfaces import virtual

    return {str(ch): len(qs) for ch, qs in virtual.channels.items() if qs}


_ZENOH_OPENED: list[Any] = []
"""Every Zenoh session this test process opened (strong references: a session a test dropped
stays open, so it is found)."""


def _record_zenoh_sessions() -> None:
    """Wrap ``zenoh.open`` so the leak check sees every session, whoever opened it."""
    import zenoh

    real = zenoh.open

    def recording_open(*args: Any, **kw: Any) -> Any:
        session = real(*args, **kw)
        _ZENOH_OPENED.append(session)
        return session

    zenoh.open = recording_open


_record_zenoh_sessions()


@pytest.fixture(autouse=True)
def _no_leaks() -> Iterator[None]:
    """Every test ends with what it started ended: no child process still running (given 10 s
    to go after the test's own fixtures stopped it), no python-can virtual bus and no Zenoh
    session still open. A leak fails the test that made it, not a later one that trips over it.
    Direct children only: the rig processes are those; theirs die with them
    (``controller/child.py``). Sessions of wider-scoped fixtures are opened before this one."""
    before, buses_before = set(_children()), _open_virtual_buses()
    sessions_before = len(_ZENOH_OPENED)
    yield
    sessions = _ZENOH_OPENED[sessions_before:]
    del _ZENOH_OPENED[sessions_before:]
    open_sessions = [str(z.zid()) for z in sessions if not z.is_closed()]
    for z in sessions:
        z.close()  # a leak fails this test only
    end = time.monotonic() + 10
    while True:
        leaked = {
            pid: " ".join(argv)
            for pid, argv in _children().items()
            if pid not in before and not _kept(argv)
        }
        if not leaked or time.monotonic() > end:
            break
        time.sleep(0.1)
    assert not leaked, f"the test left child processes running: {leaked}"
    buses = {ch: n for ch, n in _open_virtual_buses().items() if n > buses_before.get(ch, 0)}
    assert not buses, f"the test left python-can virtual buses open: {buses}"
    assert not open_sessions, f"the test left Zenoh sessions open: {open_sessions}"


@pytest.fixture(scope="session")
def rig() -> RigModel:
    return load_rig()


def ready_feedback(**kw: object):  # type: ignore[no-untyped-def]
    """Feedback of a ready machine at rest (fresh, auto, e-stop released), fields overridable."""
    import numpy as np

    from controller.sequencer import Feedback

    base: dict[str, object] = dict(
        q=np.zeros(6),
        q7_m=0.0,
        rock_drill_m=0.0,
        feed_pressure_bar=0.0,
        contact=False,
        estop=False,
        auto_mode=True,
        hydraulics_on=True,
        fresh=True,
    )
    return Feedback(**(base | kw))  # type: ignore[arg-type]


def children_of(parent_pid: int) -> list[tuple[int, str]]:
    """Live (not zombie) processes whose parent is ``parent_pid``: (pid, command line)."""
    import subprocess

    ps = subprocess.run(
        ["ps", "-eww", "-o", "pid=,ppid=,stat=,args="], capture_output=True, text=True
    ).stdout
    out = []
    for line in ps.splitlines():
        pid, ppid, stat, args = line.split(None, 3)
        if int(ppid) == parent_pid and not stat.startswith("Z"):
            out.append((int(pid), args))
    return out


def alive(pid: int) -> bool:
    """Running: a zombie (ended, not yet reaped) counts as ended."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


def touchy_rig_file(path: Path) -> Path:
    """The rig file at ``path`` with nearly every touch counted as a slide: travel on past
    0.1 mm (and a seat's give of 0.1 mm) is one, and the front touches at 10 mm/s. The
    simulated seat gives 0.5-1.5 mm on every touch, and the pressure that ends the travel
    builds in its last 0.1 mm; the reading at the touch is at most a feedback period (about
    0.1 mm at 10 mm/s) past it. The travel read is then about 0.2-1.3 mm against the 0.2 mm
    allowed (0.1 mm and a period's travel at the touch's speed). Not every touch: the low end
    meets the allowance within the encoders' noise (0.05 mm), and a rock standing out of the
    face before the slow zone is met at the fast speed, the seat given within a frame."""
    text = (ROOT / "controller" / "rigs" / "zeta_x.toml").read_text()
    for old, new in (
        ("slide_travel_m = 0.002\n", "slide_travel_m = 0.0001\n"),
        ("seat_give_m = 0.001\n", "seat_give_m = 0.0001\n"),
        ("approach_slow_m_s = 0.03\n", "approach_slow_m_s = 0.01\n"),
        # slowed to 0.01 from 0.15 m/s the feed coasts 2.8 cm through the 0.2 s valve lag
        ("approach_slow_zone_scanned_m = 0.03\n", "approach_slow_zone_scanned_m = 0.035\n"),
    ):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path.write_text(text)
    return path


SOFT_ROCK_M_S = 0.25
"""A soft rock's penetration: five times the simulator's 3 m/min (``sim/params.toml``), and half
the carriage's 0.5 m/s in air, so that the rock, not the carriage, still sets the drilling
speed (at 0.5 m/s it would be air: the depth then overshot by 7.5 mm, a cycle's travel)."""


def soft_rock(rig: RigModel) -> tuple[RigModel, SimParams]:
    """``rig`` and the simulator's parameters for a rock drilled at :data:`SOFT_ROCK_M_S`, the
    controller told so as a site tells it its rock (``expected_penetration_m_s``): the plan's
    own holes, at their depth, with the same time around the drilling (moves, approach, the
    feed's retract), and a fifth of the drilling. For a round whose drilling is not what it
    tests; the prediction's error is then a larger share of the round, not a smaller one."""
    control = rig.control.model_copy(update={"expected_penetration_m_s": SOFT_ROCK_M_S})
    return rig.model_copy(update={"control": control}), load_params().in_rock(SOFT_ROCK_M_S)


def short_plan(n_holes: int = 2, length_m: float = 0.8):  # type: ignore[no-untyped-def]
    """The first Flekkefjord holes, shortened so a system test drills them in seconds."""
    from controller.plans import load_plan
    from controller.plans.model import validate_plan_data

    plan = load_plan(PLANS / "flekkefjord.json")
    holes = []
    for h in plan.holes[:n_holes]:
        holes.append(
            {
                "id": h.id,
                "collar": list(h.collar),
                "toe": [h.collar[0] + length_m, h.collar[1], h.collar[2]],
            }
        )
    return validate_plan_data({"name": "short", "frame": "rig", "holes": holes}, "short")


def shortened(plan, length_m: float):  # type: ignore[no-untyped-def]
    """``plan`` with every hole made ``length_m`` long: the same collars, directions and types (a
    hole's accuracy is set at its collar and by its feed's pose, not by its depth), drilled in
    a fraction of the time."""
    from controller.plans.model import validate_plan_data

    doc = plan.model_dump(mode="json")
    for h in doc["holes"]:
        collar, toe = np.array(h["collar"]), np.array(h["toe"])
        h["toe"] = (collar + (toe - collar) * (length_m / np.linalg.norm(toe - collar))).tolist()
    return validate_plan_data(doc, f"{plan.name}, {length_m} m holes")


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    """One PostgreSQL server per test session (per xdist worker)."""
    from tests.postgres import postgres_server

    with postgres_server() as url:
        yield url


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """The server's database, each test run on both: a SQLite file, a real PostgreSQL."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'jumbo.db'}"
    from tests.postgres import reset

    url: str = request.getfixturevalue("postgres_url")
    reset(url)
    return url
