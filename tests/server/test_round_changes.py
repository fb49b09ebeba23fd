"""A round's changes while its rig answers, on both databases.

- A check or a start waits for the rig's answer (up to seconds) without holding SQLite's one
  write lock: logins and other rounds' changes go on meanwhile, and the rig's events are stored.
- Another request changing the same round waits for it, and then sees what it recorded.
- What the rig says last stays: a pause or an abort answered after the rig's ``finished`` never
  writes over it, and the finish waits for a change in progress rather than be written over.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

import server.db
from controller import wire
from server.db import AuditRow, EventRow, RoundRow, away_from_database, lock_for_change
from server.ingest import FOLLOW_AGAIN_S, FOLLOW_LOCK_TIMEOUT_S, Ingest
from server.link import no_reply
from tests.server_fixtures import PASSWORD, ReadyRig, Served, login, serve

ROOT = Path(__file__).resolve().parents[2]
HELD_S = 8.0
"""How long the slow rig keeps a command unanswered at most (the test lets it go sooner)."""


class SlowRig(ReadyRig):
    """A ready rig that answers ``slow`` verbs only when :attr:`go` is set."""

    def __init__(self, slow: set[str]) -> None:
        super().__init__()
        self.slow = slow
        self.asked = threading.Event()
        self.go = threading.Event()

    def command(self, rig_id: str, verb: str, payload: Any = None, timeout_s: float = 5.0) -> Any:
        if verb in self.slow:
            self.asked.set()
            assert self.go.wait(HELD_S), "the test never let the rig answer"
        return super().command(rig_id, verb, payload, timeout_s)


@pytest.fixture
def srv(tmp_path: Path, database_url: str) -> Iterator[Served]:
    yield from serve(tmp_path, database_url=database_url)


def _round(srv: Served) -> int:
    c, h = srv.as_("operator")
    plan = (ROOT / "plans" / "traelen.json").read_text()
    r = c.post("/api/plans", files={"file": ("t.json", plan)}, headers=h)
    assert r.status_code == 201, r.text
    r = c.post("/api/rounds", json={"plan_id": r.json()["id"]}, headers=h)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _in_thread(work: Any) -> tuple[threading.Thread, list[Any]]:
    out: list[Any] = []
    t = threading.Thread(target=lambda: out.append(work()))
    t.start()
    return t, out


@contextlib.contextmanager
def _kept_by_another_request(srv: Served, rid: int) -> Iterator[None]:
    """Round ``rid`` kept, for the ``with`` block, as a start or a resume keeps it while its rig
    answers: this process's hold and, on PostgreSQL, the round's lock (SQLite's committed away)."""
    holding, release = threading.Event(), threading.Event()

    def keep() -> None:
        with srv.ctx.db.session() as s:
            lock_for_change(s, "rounds", rid, hold=True)
            away_from_database(s)  # as a request waiting on its rig
            holding.set()
            release.wait(30)

    keeper, _ = _in_thread(keep)
    assert holding.wait(10)
    try:
        yield
    finally:
        release.set()
        keeper.join(15)


def _status(srv: Served, rid: int) -> str:
    with srv.ctx.db.session() as s:
        rnd = s.get(RoundRow, rid)
        assert rnd is not None
        return rnd.status


@pytest.mark.parametrize("verb", ["check", "start"])
def test_while_the_rig_answers_logins_other_rounds_and_its_events_go_on(
    srv: Served, verb: str
) -> None:
    rig = SlowRig({verb})
    srv.ctx.hub = rig  # type: ignore[assignment]
    c, h = srv.as_("operator")
    rid, other = _round(srv), _round(srv)
    if verb == "start":
        assert c.post(f"/api/rounds/{rid}/check", headers=h).status_code == 200
        assert c.post(f"/api/rounds/{rid}/approve", headers=h).status_code == 200
    asking, answer = _in_thread(lambda: c.post(f"/api/rounds/{rid}/{verb}", headers=h))
    assert rig.asked.wait(10), "the request never reached the rig"
    try:
        # a login writes its session: it would wait on a held write lock, then 503
        with TestClient(srv.app) as fresh:
            login(fresh, "vera", PASSWORD)
        r = c.put(f"/api/rounds/{other}/excluded", json={"holes": ["7"]}, headers=h)
        assert r.status_code == 200, r.text
        ev = wire.Event(
            rig_id="r1", boot="b", seq=1, kind=wire.EventKind.PHASE, t_s=1.0,
            data=wire.PhaseEntered(phase="IDLE", hole=None).model_dump(mode="json"),
        )  # fmt: skip
        Ingest(srv.ctx).on_event(ev)  # the rig's event stored, not waited out
        with srv.ctx.db.session() as s:
            stored = s.scalars(select(EventRow.seq).where(EventRow.rig_id == "r1")).all()
        assert stored == [1]
        assert asking.is_alive(), "the rig has not answered yet: all of the above went first"
    finally:
        rig.go.set()
        asking.join(15)
    assert answer[0].status_code == 200, answer[0].text
    assert answer[0].json()["status"] == {"check": "checked", "start": "running"}[verb]


def test_another_change_of_the_same_round_waits_for_the_rigs_answer_and_sees_it(
    srv: Served,
) -> None:
    rig = SlowRig({"start"})
    srv.ctx.hub = rig  # type: ignore[assignment]
    c, h = srv.as_("operator")
    rid = _round(srv)
    assert c.post(f"/api/rounds/{rid}/check", headers=h).status_code == 200
    assert c.post(f"/api/rounds/{rid}/approve", headers=h).status_code == 200
    starting, started = _in_thread(lambda: c.post(f"/api/rounds/{rid}/start", headers=h))
    assert rig.asked.wait(10)
    excluding, excluded = _in_thread(
        lambda: c.put(f"/api/rounds/{rid}/excluded", json={"holes": ["7"]}, headers=h)
    )
    time.sleep(0.5)
    # had it gone through, the rig would drill holes its round no longer has
    assert excluding.is_alive(), "the exclusion did not wait for the start"
    assert _status(srv, rid) == "approved"
    rig.go.set()
    starting.join(15)
    excluding.join(15)
    assert started[0].status_code == 200, started[0].text
    assert excluded[0].status_code == 409, excluded[0].text
    assert "running" in excluded[0].json()["detail"]
    assert _status(srv, rid) == "running"
    t0 = time.monotonic()  # the round's hold was released: a later change does not wait
    r = c.post(f"/api/rounds/{rid}/pause", headers=h)
    assert r.status_code == 200 and r.json()["status"] == "paused", r.text
    assert time.monotonic() - t0 < 5.0


def _finished(srv: Served, rid: int, seq: int) -> wire.Event:
    with srv.ctx.db.session() as s:
        rnd = s.get(RoundRow, rid)
        assert rnd is not None
        name = rnd.rig_round
    return wire.Event(
        rig_id="r1", boot="b", seq=seq, kind=wire.EventKind.ROUND_FINISHED, t_s=9.0,
        data=wire.RoundFinished(round=name, drilled=("1",), skipped=()).model_dump(mode="json"),
    )  # fmt: skip


def _running(srv: Served) -> int:
    c, h = srv.as_("operator")
    rid = _round(srv)
    for verb in ("check", "approve", "start"):
        r = c.post(f"/api/rounds/{rid}/{verb}", headers=h)
        assert r.status_code == 200, r.text
    return rid


@pytest.mark.parametrize("verb", ["pause", "abort"])
def test_a_pause_or_abort_answered_after_the_rig_finished_keeps_the_finish(
    srv: Served, verb: str
) -> None:
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    c, h = srv.as_("operator")
    rid = _running(srv)
    rig = SlowRig({verb})
    srv.ctx.hub = rig  # type: ignore[assignment]
    asking, answer = _in_thread(lambda: c.post(f"/api/rounds/{rid}/{verb}", headers=h))
    assert rig.asked.wait(10)
    Ingest(srv.ctx).on_event(_finished(srv, rid, 1))  # the last hole done, meanwhile
    assert _status(srv, rid) == "finished"
    rig.go.set()
    asking.join(15)
    assert answer[0].status_code == 200, answer[0].text
    assert _status(srv, rid) == "finished"


def test_the_rigs_finish_waits_for_a_change_in_progress_and_is_not_written_over(
    srv: Served,
) -> None:
    """The rig's event arrives while a request holds the round (as a pause's record does after
    reading it): the finish is written after that request's commit, not under it."""
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    rid = _running(srv)
    holding, wrote = threading.Event(), threading.Event()

    def pause_record() -> None:
        with srv.ctx.db.session() as s:
            lock_for_change(s, "rounds", rid, hold=True)
            rnd = s.get(RoundRow, rid, populate_existing=True)
            assert rnd is not None and rnd.status == "running"
            holding.set()
            assert wrote.wait(10)
            rnd.status = "paused"

    recording, _ = _in_thread(pause_record)
    assert holding.wait(10)
    storing, _ = _in_thread(lambda: Ingest(srv.ctx).on_event(_finished(srv, rid, 2)))
    time.sleep(0.5)
    assert _status(srv, rid) == "running", "the finish did not wait for the change in progress"
    wrote.set()
    recording.join(15)
    storing.join(30)
    assert not storing.is_alive()
    assert _status(srv, rid) == "finished"


def test_the_round_shows_each_holes_slides_and_how_often_it_was_collared_again(
    srv: Served,
) -> None:
    """The console's hole table (issue 15): per hole, the touches the front slid on and the
    collarings again, from the rig's ``hole_slid`` events; a slide is no status of its own."""
    rig = SlowRig(set())
    srv.ctx.hub = rig  # type: ignore[assignment]
    rid = _running(srv)
    ingest = Ingest(srv.ctx)
    for seq, (attempt, action) in enumerate([(1, "recollar"), (2, "kept")], start=10):
        slid = wire.HoleSlid(
            hole="3", attempt=attempt, travel_m=0.006, lateral_m=None, limit_m=0.02,
            action=action,  # type: ignore[arg-type]
        )  # fmt: skip
        ev = wire.Event(
            rig_id="r1", boot="b", seq=seq, kind=wire.EventKind.HOLE_SLID, t_s=float(seq),
            data=slid.model_dump(mode="json"),
        )  # fmt: skip
        ingest.on_event(ev)
    c, h = srv.as_("viewer")
    holes = {x["id"]: x for x in c.get(f"/api/rounds/{rid}", headers=h).json()["holes"]}
    assert (holes["3"]["slides"], holes["3"]["recollars"]) == (2, 1)
    assert holes["3"]["status"] == "planned"  # no hole_started yet: a slide changes no status
    assert all((x["slides"], x["recollars"]) == (0, 0) for k, x in holes.items() if k != "3")


class LatchedRig(ReadyRig):
    """A rig in e-stop on round ``name``, which its reset leaves paused."""

    def __init__(self, srv: Served, rid: int) -> None:
        super().__init__()
        self.now = _state(srv, rid, "ESTOP")

    def state(self, rig_id: str, max_age_s: float = 2.0) -> wire.State:
        return self.now

    def command(self, rig_id: str, verb: str, payload: Any = None, timeout_s: float = 5.0) -> Any:
        if verb == "reset":
            return wire.Reply(ok=True, data={"phase": "PAUSED"})
        return super().command(rig_id, verb, payload, timeout_s)


@pytest.mark.parametrize(
    ("verb", "phase"), [("pause", "PAUSED"), ("abort", "ABORTED"), ("reset", "PAUSED")]
)
def test_what_the_rig_did_while_another_request_kept_the_round_is_answered_and_audited(
    srv: Served, verb: str, phase: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A pause, an abort or a rig's reset the rig obeyed, while another request keeps the round
    past the lock's patience (a start or a resume waiting on a slow rig): the rig has acted, so
    the answer is no 503 "nothing changed" and the act is audited; the status follows the rig's
    phase."""
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    c, h = srv.as_("operator")
    rid = _running(srv)
    path = f"/api/rounds/{rid}/{verb}"
    if verb == "reset":
        _rig_in(srv, Ingest(srv.ctx), rid, "ESTOP", "estop")
        srv.ctx.hub = LatchedRig(srv, rid)  # type: ignore[assignment]
        path = "/api/rigs/r1/reset"
    monkeypatch.setattr(server.db, "LOCK_TIMEOUT_S", 0.5)  # the patience, shortened
    with _kept_by_another_request(srv, rid):
        r = c.post(path, headers=h)
    assert r.status_code == 200, r.text
    with srv.ctx.db.session() as s:
        rows = s.scalars(
            select(AuditRow).where(AuditRow.round_id == rid, AuditRow.action == verb)
        ).all()
        assert [x.username for x in rows] == ["olga"]
        assert "left to the rig's phase" in rows[0].detail
    _rig_in(srv, Ingest(srv.ctx), rid, phase, phase.lower())


class QueuedRig(ReadyRig):
    """A ready rig whose hub queues the event worker's jobs until the test runs them."""

    def __init__(self) -> None:
        super().__init__()
        self.jobs: list[Any] = []

    def defer(self, job: Any) -> None:
        self.jobs.append(job)

    def heard(self, ingest: Ingest, st: wire.State) -> None:
        """As the hub does with a state: kept as the rig's last, then handed to the ingest."""
        self.states[st.rig_id] = st
        ingest.on_state(st)

    def run_jobs(self) -> None:
        jobs, self.jobs = self.jobs, []
        for job in jobs:
            job()


def test_a_state_queued_before_the_rig_paused_does_not_write_over_the_pauses_record(
    srv: Served,
) -> None:
    """The worker is behind: the rig's drilling state waits in its queue while the rig pauses
    and the operator's pause is recorded. Run after that record, the drilling state's follow
    would write ``running`` over it (until the paused state's own follow came); the rig's last
    state is paused, so the stale follow is dropped and the round stays paused throughout."""
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    rid = _running(srv)
    rig = QueuedRig()
    srv.ctx.hub = rig  # type: ignore[assignment]
    ingest = Ingest(srv.ctx)
    rig.heard(ingest, _state(srv, rid, "MOVE"))
    rig.run_jobs()
    rig.heard(ingest, _state(srv, rid, "DRILL"))  # a drilling state, still queued when ...
    rig.states["r1"] = _state(srv, rid, "PAUSED")  # ... the rig pauses
    with srv.ctx.db.session() as s:  # and the operator's pause is recorded
        lock_for_change(s, "rounds", rid, hold=True)
        rnd = s.get(RoundRow, rid, populate_existing=True)
        assert rnd is not None
        rnd.status = "paused"
    rig.run_jobs()
    assert _status(srv, rid) == "paused"
    rig.heard(ingest, _state(srv, rid, "PAUSED"))
    rig.run_jobs()
    assert _status(srv, rid) == "paused"
    rig.heard(ingest, _state(srv, rid, "DRILL"))  # resumed: followed as ever
    rig.run_jobs()
    assert _status(srv, rid) == "running"


@pytest.mark.parametrize(
    ("verb", "heard", "recorded"), [("pause", "DRILL", "paused"), ("resume", "PAUSED", "running")]
)
def test_a_state_heard_before_the_rig_answered_a_command_does_not_write_over_its_record(
    srv: Served, verb: str, heard: str, recorded: str
) -> None:
    """The worker is behind: a state heard before the rig answered a pause (or a resume) waits
    in its queue while the operator's command is recorded, and the rig's newer state has not
    come yet. Run after that record, its follow would write the old phase over it (running
    over the pause, paused over the resume); it is stale, so it is dropped, and the rig's next
    state is followed as a new phase."""
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    c, h = srv.as_("operator")
    rid = _running(srv)
    if verb == "resume":
        assert c.post(f"/api/rounds/{rid}/pause", headers=h).status_code == 200
    rig = QueuedRig()
    srv.ctx.hub = rig  # type: ignore[assignment]
    ingest = Ingest(srv.ctx)
    rig.heard(ingest, _state(srv, rid, heard))  # queued: the worker is behind
    time.sleep(0.01)  # (the monotonic clock moves on before the rig answers)
    r = c.post(f"/api/rounds/{rid}/{verb}", headers=h)
    assert r.status_code == 200 and r.json()["status"] == recorded, r.text
    rig.run_jobs()
    assert _status(srv, rid) == recorded
    phase = {"paused": "PAUSED", "running": "MOVE"}[recorded]
    rig.heard(ingest, _state(srv, rid, phase))  # the rig's own word on it: followed
    rig.run_jobs()
    assert _status(srv, rid) == recorded
    rig.heard(ingest, _state(srv, rid, "FAULT"))  # and what it does next
    rig.run_jobs()
    assert _status(srv, rid) == "fault"


def test_after_a_dropped_stale_follow_the_rigs_next_state_of_that_phase_is_followed_at_once(
    srv: Served,
) -> None:
    """A drilling state heard before the rig answered a pause is dropped; if the rig's next
    word is drilling again (another console resumed it, say), that state is followed at once as
    a new phase, not a second later as a repeat of the one dropped."""
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    c, h = srv.as_("operator")
    rid = _running(srv)
    rig = QueuedRig()
    srv.ctx.hub = rig  # type: ignore[assignment]
    ingest = Ingest(srv.ctx)
    rig.heard(ingest, _state(srv, rid, "DRILL"))  # queued: the worker is behind
    t0 = time.monotonic()
    time.sleep(0.01)  # (the monotonic clock moves on before the rig answers)
    assert c.post(f"/api/rounds/{rid}/pause", headers=h).json()["status"] == "paused"
    rig.run_jobs()
    assert _status(srv, rid) == "paused"  # the stale follow dropped
    rig.heard(ingest, _state(srv, rid, "DRILL"))  # the rig drills again
    rig.run_jobs()
    took = time.monotonic() - t0
    assert took < FOLLOW_AGAIN_S, f"too slow to tell a new phase from a repeat ({took:.2f} s)"
    assert _status(srv, rid) == "running"


def test_a_follow_gives_up_on_a_round_a_change_keeps_and_follows_it_after(
    srv: Served, database_url: str
) -> None:
    """A start or a resume keeps its round while its rig answers; on PostgreSQL its lock too.
    The event worker's follow of that round gives up within FOLLOW_LOCK_TIMEOUT_S rather than
    hold back every rig's events for the seconds the rig takes (SQLite: the change committed
    away, the follow is written at once), and the rig's next state follows it once it is done."""
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    rid = _running(srv)
    rig = QueuedRig()
    srv.ctx.hub = rig  # type: ignore[assignment]
    ingest = Ingest(srv.ctx)
    with _kept_by_another_request(srv, rid):
        rig.heard(ingest, _state(srv, rid, "PAUSED"))
        t0 = time.monotonic()
        rig.run_jobs()
        took = time.monotonic() - t0
        meanwhile = _status(srv, rid)
    assert took < FOLLOW_LOCK_TIMEOUT_S + 1.0, f"the follow waited {took:.1f} s"
    assert meanwhile == ("paused" if database_url.startswith("sqlite") else "running")
    time.sleep(FOLLOW_AGAIN_S)
    rig.heard(ingest, _state(srv, rid, "PAUSED"))  # the same phase, its next check
    rig.run_jobs()
    assert _status(srv, rid) == "paused"


def _state(srv: Served, rid: int, phase: str) -> wire.State:
    """A state of the rig drilling round ``rid``, in ``phase``."""
    with srv.ctx.db.session() as s:
        rnd = s.get(RoundRow, rid)
        assert rnd is not None
        name = rnd.rig_round
    return wire.State(
        rig_id="r1", t_s=0.0, phase=phase, round_id=name, hole="1", joints=(0.0,) * 6,
        q7_m=0.0, rock_drill_m=0.0, valves=(0,) * 8, faults=(), drilled=(), skipped=(),
        supervised=True, machine_ok=True,
    )  # fmt: skip


def _rig_in(srv: Served, ingest: Ingest, rid: int, phase: str, status: str) -> None:
    """The rig's states in ``phase`` reach the server (every 0.1 s, as a rig's do) until it
    has followed them to ``status``."""
    st = _state(srv, rid, phase)
    deadline = time.monotonic() + 10
    while True:
        ingest.on_state(st)
        time.sleep(0.1)
        if _status(srv, rid) == status:
            return
        assert time.monotonic() < deadline, f"the rig's {phase} never became {status}"


@pytest.fixture
def on_sqlite(tmp_path: Path) -> Iterator[Served]:
    yield from serve(tmp_path)


def _rig_stops_while_kept(
    srv: Served, ingest: Ingest, rid: int, phases: list[str], stopped: str, sqlite: bool
) -> None:
    """While a request keeps round ``rid`` waiting on its rig, the rig goes through ``phases``,
    the last a stop. SQLite: the request committed away, each is followed at once. PostgreSQL:
    the request keeps the round's lock, so each follow gives up (FOLLOW_LOCK_TIMEOUT_S), the
    stop's noted as not followed."""
    if sqlite:
        for phase in phases[:-1]:
            _rig_in(srv, ingest, rid, phase, "running")
        _rig_in(srv, ingest, rid, phases[-1], stopped)
        return
    before = srv.ctx.stops_not_followed.get(rid, 0)
    for phase in phases:
        ingest.on_state(_state(srv, rid, phase))
    deadline = time.monotonic() + 10
    while srv.ctx.stops_not_followed.get(rid, 0) == before:
        assert time.monotonic() < deadline, "the stop's follow never gave up"
        time.sleep(0.05)


@pytest.mark.parametrize(("phase", "stopped"), [("ESTOP", "estop"), ("FAULT", "fault")])
def test_a_resume_answered_after_the_rig_stopped_again_keeps_the_stop(
    srv: Served, database_url: str, phase: str, stopped: str
) -> None:
    """While the rig answers a resume, it resumes and stops again: the resume's record must not
    write ``running`` over that stop. SQLite: the server follows the rig to running and back
    to the status the resume saw (``rounds.status_changes`` tells). PostgreSQL: the resume
    keeps the round's lock, the follows give up, and the stop is noted as not followed."""
    sqlite = database_url.startswith("sqlite")
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    c, h = srv.as_("operator")
    rid = _running(srv)
    ingest = Ingest(srv.ctx)
    _rig_in(srv, ingest, rid, phase, stopped)
    rig = SlowRig({"resume"})
    srv.ctx.hub = rig  # type: ignore[assignment]
    asking, answer = _in_thread(lambda: c.post(f"/api/rounds/{rid}/resume", headers=h))
    assert rig.asked.wait(10)
    try:
        _rig_stops_while_kept(srv, ingest, rid, ["MOVE", phase], stopped, sqlite)
    finally:
        rig.go.set()
        asking.join(15)
    assert answer[0].status_code == 200, answer[0].text
    assert _status(srv, rid) == stopped
    # with nothing heard from the rig meanwhile, the resume records that the round runs
    r = c.post(f"/api/rounds/{rid}/resume", headers=h)
    assert r.status_code == 200 and r.json()["status"] == "running", r.text


def test_a_start_answered_after_the_rig_stopped_is_not_recorded_running(
    srv: Served, database_url: str
) -> None:
    """The rig starts and faults while the server waits for its answer to the start: the start
    records no ``running`` over it (SQLite: the fault was followed meanwhile; PostgreSQL: it
    was not, and the round waits for the rig's next state), and that state follows it."""
    sqlite = database_url.startswith("sqlite")
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    c, h = srv.as_("operator")
    rid = _round(srv)
    for verb in ("check", "approve"):
        assert c.post(f"/api/rounds/{rid}/{verb}", headers=h).status_code == 200
    rig = SlowRig({"start"})
    srv.ctx.hub = rig  # type: ignore[assignment]
    ingest = Ingest(srv.ctx)
    asking, answer = _in_thread(lambda: c.post(f"/api/rounds/{rid}/start", headers=h))
    assert rig.asked.wait(10)
    try:
        _rig_stops_while_kept(srv, ingest, rid, ["MOVE", "FAULT"], "fault", sqlite)
    finally:
        rig.go.set()
        asking.join(15)
    assert answer[0].status_code == 200, answer[0].text
    assert _status(srv, rid) == ("fault" if sqlite else "approved")
    time.sleep(FOLLOW_AGAIN_S)
    _rig_in(srv, ingest, rid, "FAULT", "fault")


def test_a_status_written_out_of_the_rigs_order_is_set_right_by_its_next_state(
    on_sqlite: Served,
) -> None:
    """A pause that reached the rig before a resume, but was recorded after it: the round says
    paused while the rig runs, and no new phase comes to correct it. The rig's states check
    the status again every FOLLOW_AGAIN_S, so it is set right within a second."""
    srv = on_sqlite
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    rid = _running(srv)
    ingest = Ingest(srv.ctx)
    _rig_in(srv, ingest, rid, "MOVE", "running")
    with srv.ctx.db.session() as s:  # the pause's record, after the rig ran again
        lock_for_change(s, "rounds", rid, hold=True)
        rnd = s.get(RoundRow, rid, populate_existing=True)
        assert rnd is not None
        rnd.status = "paused"
    t0 = time.monotonic()
    _rig_in(srv, ingest, rid, "MOVE", "running")  # the same phase: at its next check
    assert time.monotonic() - t0 < FOLLOW_AGAIN_S + 2.0


class SilentRig(ReadyRig):
    """A rig that says nothing back to ``silent`` verbs, as the hub reports a timeout."""

    def __init__(self, silent: set[str]) -> None:
        super().__init__()
        self.silent = silent

    def command(self, rig_id: str, verb: str, payload: Any = None, timeout_s: float = 5.0) -> Any:
        if verb in self.silent:
            return no_reply(rig_id, timeout_s)
        return super().command(rig_id, verb, payload, timeout_s)


def _audits(srv: Served, action: str) -> list[AuditRow]:
    with srv.ctx.db.session() as s:
        return list(s.scalars(select(AuditRow).where(AuditRow.action == action)).all())


@pytest.mark.parametrize("verb", ["start", "pause", "resume", "abort", "reset"])
def test_a_command_the_rig_did_not_answer_is_on_the_record_and_said_so(
    srv: Served, verb: str
) -> None:
    """No answer is not a refusal: the rig may have acted on it. The command is audited as sent
    (a 504 says the rig may have acted), the round's status is left to the rig's phase; a
    command the rig refused is not audited (it did nothing)."""
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    c, h = srv.as_("operator")
    if verb == "start":
        rid = _round(srv)
        for step in ("check", "approve"):
            assert c.post(f"/api/rounds/{rid}/{step}", headers=h).status_code == 200
    else:
        rid = _running(srv)
    before = _status(srv, rid)
    srv.ctx.hub = SilentRig({verb})  # type: ignore[assignment]
    path = f"/api/rigs/r1/{verb}" if verb == "reset" else f"/api/rounds/{rid}/{verb}"
    if verb == "reset":  # the rig is on the round, as its state says
        st = _state(srv, rid, "ESTOP")
        srv.ctx.hub.state = lambda rig_id, max_age_s=2.0: st  # type: ignore[method-assign]
    r = c.post(path, headers=h)
    assert r.status_code == 504, r.text
    assert "did not answer" in r.json()["detail"] and "may have acted" in r.json()["detail"]
    assert _status(srv, rid) == before
    rows = _audits(srv, verb)
    if verb == "start":
        rows = [x for x in rows if x.round_id == rid]
    said = [x for x in rows if "no reply from rig r1" in x.detail]
    assert len(said) == 1, [x.detail for x in rows]
    assert said[0].username == "olga" and said[0].round_id == rid
    assert "left to the rig's phase" in said[0].detail

    class Refusing(ReadyRig):
        def command(self, rig_id: str, v: str, payload: Any = None, timeout_s: float = 5.0) -> Any:
            return (
                wire.Reply(ok=False, reason="not now")
                if v == verb
                else super().command(rig_id, v, payload, timeout_s)
            )

    srv.ctx.hub = Refusing()  # type: ignore[assignment]
    r = c.post(path, headers=h)
    assert r.status_code == 409 and "not now" in r.text, r.text
    assert len(_audits(srv, verb)) == len(rows)


@pytest.mark.parametrize("where", ["round", "rig"])
def test_an_estop_the_rig_did_not_confirm_is_on_the_record(srv: Served, where: str) -> None:
    """Pressed, and the rig said nothing: the console says so loudly (409), and the press is
    audited all the same, the round's status untouched."""
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    c, h = srv.as_("operator")
    rid = _running(srv)
    srv.ctx.hub = SilentRig({"estop"})  # type: ignore[assignment]
    st = _state(srv, rid, "DRILL")  # the rig's last word: drilling the round
    srv.ctx.hub.state = lambda rig_id, max_age_s=2.0: st  # type: ignore[method-assign]
    path = f"/api/rounds/{rid}/estop" if where == "round" else "/api/rigs/r1/estop"
    r = c.post(path, headers=h)
    assert r.status_code == 409 and "did not confirm the e-stop" in r.text, r.text
    deadline = time.monotonic() + 10
    while not (rows := _audits(srv, "estop")):  # written on the event worker, after the answer
        assert time.monotonic() < deadline, "the unconfirmed e-stop was never audited"
        time.sleep(0.05)
    assert len(rows) == 1 and rows[0].username == "olga"
    assert rows[0].detail.startswith("not confirmed: rig r1: no reply from rig r1")
    assert rows[0].round_id == rid
    assert _status(srv, rid) == "running"


@pytest.mark.parametrize("confirmed", [True, False])
def test_an_estop_pressed_on_another_rounds_page_is_recorded_under_the_round_it_stopped(
    srv: Served, confirmed: bool
) -> None:
    """Round B drills on r1; the e-stop is pressed on round A's page (A created only: every
    page has the button, and it stops the rig whatever the round). The record is B's, saying
    where it was pressed, and B's status is the e-stop's; A is untouched."""
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    c, h = srv.as_("operator")
    b = _running(srv)
    a = _round(srv)
    if not confirmed:
        srv.ctx.hub = SilentRig({"estop"})  # type: ignore[assignment]
    st = _state(srv, b, "DRILL")
    srv.ctx.hub.state = lambda rig_id, max_age_s=2.0: st  # type: ignore[method-assign]
    r = c.post(f"/api/rounds/{a}/estop", headers=h)
    assert r.status_code == (200 if confirmed else 409), r.text
    deadline = time.monotonic() + 10
    while not (rows := _audits(srv, "estop")):  # written on the event worker, after the answer
        assert time.monotonic() < deadline, "the e-stop was never audited"
        time.sleep(0.05)
    assert [x.round_id for x in rows] == [b], [(x.round_id, x.detail) for x in rows]
    if confirmed:
        assert rows[0].detail == f"pressed on round {a}'s page"
        deadline = time.monotonic() + 10
        while _status(srv, b) != "estop":
            assert time.monotonic() < deadline, _status(srv, b)
            time.sleep(0.05)
    else:
        assert rows[0].detail.startswith("not confirmed: rig r1")
        assert _status(srv, b) == "running"
    assert _status(srv, a) == "created"


class CoastingRig(ReadyRig):
    """A rig that refuses ``refusals`` resumes first, each with ``code``, then takes it."""

    def __init__(self, refusals: int, code: str) -> None:
        super().__init__()
        self.refusals, self.code, self.asked = refusals, code, 0

    def command(self, rig_id: str, verb: str, payload: Any = None, timeout_s: float = 5.0) -> Any:
        if verb == "resume":
            self.asked += 1
            if self.asked <= self.refusals:
                reason = "the boom is still coming to rest from the stop (9 mrad/s or mm/s)"
                return wire.Reply(ok=False, reason=reason, code=self.code)  # type: ignore[arg-type]
        return super().command(rig_id, verb, payload, timeout_s)


@pytest.mark.parametrize(
    ("refusals", "code", "status", "asked"),
    [
        (1, wire.COASTING, 200, 2),  # coasting a moment ago: sent again once it has stopped
        (2, wire.COASTING, 409, 2),  # still coasting: once more only, then the rig's reason
        (1, "", 409, 1),  # the same words without the code: another refusal, sent once
    ],
)
def test_a_resume_refused_while_the_boom_coasts_is_sent_again_once(
    srv: Served, refusals: int, code: str, status: int, asked: int
) -> None:
    """The console's resume right after a stop, the boom still coasting: the rig refuses it with
    the code ``coasting``, and the server sends it once more ``REST_WAIT_S`` later, by the code,
    not by the words of the reason."""
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    c, h = srv.as_("operator")
    rid = _running(srv)
    ingest = Ingest(srv.ctx)
    _rig_in(srv, ingest, rid, "PAUSED", "paused")
    rig = CoastingRig(refusals, code)
    srv.ctx.hub = rig  # type: ignore[assignment]
    r = c.post(f"/api/rounds/{rid}/resume", headers=h)
    assert r.status_code == status, r.text
    assert rig.asked == asked
    if status == 409:
        assert "still coming to rest" in r.json()["detail"]
        assert _status(srv, rid) == "paused"


def test_the_3d_view_shows_the_round_the_rig_is_on_not_a_newer_one(srv: Served) -> None:
    """A round drilling while the next is planned: its own holes are under the boom; with the
    rig on no round of this server's, the rig's newest."""
    from server.viewer import round_shown

    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    drilling = _running(srv)
    newer = _round(srv)
    hub = LatchedRig(srv, drilling)
    hub.now = _state(srv, drilling, "DRILL")
    srv.ctx.hub = hub  # type: ignore[assignment]
    c, h = srv.as_("viewer")

    def drawn() -> int:  # what the 3D view draws
        with srv.ctx.db.session() as s:
            return int(round_shown(s, srv.ctx, "r1").id)

    # the viewer draws the round the rig is on; each round's page and the rigs' list name it
    assert drawn() == drilling
    assert c.get(f"/api/rounds/{drilling}", headers=h).json()["viewer_round"] == drilling
    assert c.get(f"/api/rounds/{newer}", headers=h).json()["viewer_round"] == drilling
    assert c.get("/api/rigs", headers=h).json()[0]["viewer_round"] == drilling
    hub.now = hub.now.model_copy(update={"round_id": None, "phase": "IDLE"})
    assert drawn() == newer
    assert c.get(f"/api/rounds/{drilling}", headers=h).json()["viewer_round"] == newer
    assert c.get("/api/rigs", headers=h).json()[0]["viewer_round"] == newer


def test_a_calibrations_events_are_kept_as_the_rigs_under_no_round(srv: Served) -> None:
    srv.ctx.hub = ReadyRig()  # type: ignore[assignment]
    _running(srv)  # the rig's current round, by this server's record
    ingest = Ingest(srv.ctx)
    for seq, data in enumerate(
        [
            wire.PoseHeld(session="cal-1", index=0, readings=(0.0,) * 6),
            wire.CalibrationEnded(session="cal-1", status="stopped", reason="e-stop: test"),
        ],
        start=1,
    ):
        ingest.on_event(
            wire.Event(
                rig_id="r1", boot="b", seq=seq, kind=data.kind, t_s=1.0, data=data.model_dump()
            )
        )
    with srv.ctx.db.session() as s:
        rows = s.scalars(select(EventRow).where(EventRow.boot == "b")).all()
        assert [(r.kind, r.round_id) for r in rows] == [
            ("pose_held", None),
            ("calibration_ended", None),
        ]
