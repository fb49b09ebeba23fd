"""A round's holes and a plan's answer, kept between reads (``server/kept.py``), are never staler
than the database: after any sequence of what changes a round's holes (its checks, exclusions,
the rig's hole events, as-drilled surveys), each read answers what a server with nothing kept
answers. On both databases."""

from __future__ import annotations

import json
import sqlite3
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule
from sqlalchemy import event
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from controller import wire
from server.db import RoundRow
from server.deps import PLAN_ANSWERS_KEPT, ROUNDS_KEPT
from server.ingest import Ingest
from server.kept import Kept
from tests.server_fixtures import ReadyRig, Served, drilled, serve

ROOT = Path(__file__).resolve().parents[2]
HOLES = [str(i) for i in range(1, 8)]
"""The Trælen plan's holes."""


class CheckedRig(ReadyRig):
    """A ready rig whose check finds :attr:`unreachable` out of reach."""

    def __init__(self) -> None:
        super().__init__()
        self.unreachable: set[str] = set()

    def command(self, rig_id: str, verb: str, payload: Any = None, timeout_s: float = 5.0) -> Any:
        reply = super().command(rig_id, verb, payload, timeout_s)
        if verb != "check":
            return reply
        data = wire.CheckReply.model_validate(reply.data)
        holes = tuple(
            h.model_copy(update={"reachable": False, "reason": "beyond the boom"})
            if h.id in self.unreachable
            else h
            for h in data.holes
        )
        return wire.Reply(ok=True, data=data.model_copy(update={"holes": holes}).model_dump())


@pytest.fixture
def srv(tmp_path: Path, database_url: str) -> Iterator[Served]:
    yield from serve(tmp_path, database_url=database_url)


def _unkept(srv: Served, path: str) -> Any:
    """``path`` as a server with nothing kept answers it."""
    kept = srv.ctx.kept_holes, srv.ctx.kept_plans
    srv.ctx.kept_holes, srv.ctx.kept_plans = Kept(ROUNDS_KEPT), Kept(PLAN_ANSWERS_KEPT)
    try:
        c, _ = srv.as_("viewer")
        return c.get(path).json()
    finally:
        srv.ctx.kept_holes, srv.ctx.kept_plans = kept


def _hole_event(hole: str, kind: str, e_m: float) -> wire.EventData:
    collar, toe = (10.0, 0.0, 1.0), (15.0, 0.0, 1.0)
    return {
        "started": lambda: wire.HoleStarted(hole=hole, joints=(0.0,) * 6, move_s=5.0),
        "collared": lambda: wire.HoleCollared(
            hole=hole, collar_rig_m=collar, deviation_m=(e_m, 0.0, 0.0), e_m=e_m,
            feeder_telescope_m=1.0,
        ),
        "drilled": lambda: wire.HoleDrilled(
            hole=hole, depth_m=5.0, collar_rig_m=collar, toe_rig_m=toe
        ),
        "skipped": lambda: wire.HoleSkipped(hole=hole, reason="rock contact lost"),
        "slid": lambda: wire.HoleSlid(
            hole=hole, attempt=1, travel_m=0.01, lateral_m=None, limit_m=0.02, action="recollar"
        ),
    }[kind]()  # fmt: skip


def test_whatever_changes_a_round_its_kept_holes_answer_as_if_made_afresh(srv: Served) -> None:
    rig = CheckedRig()
    srv.ctx.hub = rig  # type: ignore[assignment]
    c, h = srv.as_("operator")
    plan = (ROOT / "plans" / "traelen.json").read_text()
    r = c.post("/api/plans", files={"file": ("t.json", plan)}, headers=h)
    assert r.status_code == 201, r.text
    plan_id = r.json()["id"]
    as_drilled = json.loads((ROOT / "plans" / "traelen-as-drilled.json").read_text())
    ingest = Ingest(srv.ctx)

    class Round(RuleBasedStateMachine):
        @initialize()
        def new_round(self) -> None:
            r = c.post("/api/rounds", json={"plan_id": plan_id}, headers=h)
            assert r.status_code == 201, r.text
            self.rid = int(r.json()["id"])
            self.name = r.json()["rig_round"]
            self.boot, self.seq = uuid.uuid4().hex[:12], 0

        @rule(unreachable=st.sets(st.sampled_from(HOLES), max_size=3))
        def check(self, unreachable: set[str]) -> None:
            rig.unreachable = unreachable
            r = c.post(f"/api/rounds/{self.rid}/check", headers=h)
            assert r.status_code in (200, 409), r.text  # 409: started, no check any more

        @rule(holes=st.lists(st.sampled_from(HOLES), max_size=3, unique=True))
        def exclude(self, holes: list[str]) -> None:
            r = c.put(f"/api/rounds/{self.rid}/excluded", json={"holes": holes}, headers=h)
            assert r.status_code in (200, 409), r.text

        @rule(
            hole=st.sampled_from(HOLES),
            kinds=st.sampled_from(
                [["started"], ["collared"], ["drilled"], ["skipped"], ["slid"]]
                + [["started", "collared", "drilled"]] * 3  # a hole drilled, as most are
            ),
            e_m=st.floats(0.0, 0.2),
        )
        def rig_events(self, hole: str, kinds: list[str], e_m: float) -> None:
            if self.seq == 0:  # started, as the console's start would leave it
                with srv.ctx.db.session() as db:
                    row = db.get(RoundRow, self.rid)
                    assert row is not None
                    row.status = "running"
                self._send(wire.RoundStarted(round=self.name, holes=()))
            for kind in kinds:
                self._send(_hole_event(hole, kind, e_m))

        def _send(self, data: wire.EventData) -> None:
            self.seq += 1
            ingest.on_event(
                wire.Event(
                    rig_id="r1", boot=self.boot, seq=self.seq, kind=data.kind,
                    t_s=float(self.seq), data=data.model_dump(mode="json"),
                )
            )  # fmt: skip

        @rule(dx=st.floats(-0.3, 0.3))
        def survey_as_drilled(self, dx: float) -> None:
            doc = json.loads(json.dumps(as_drilled))
            for x in doc["holes"]:
                x["collar"][1] += dx
            r = c.post(
                f"/api/rounds/{self.rid}/as-drilled",
                files={"file": ("ad.json", json.dumps(doc).encode())},
                headers=h,
            )
            assert r.status_code in (200, 409), r.text  # 409: nothing drilled yet

        @rule()
        def read_the_plan(self) -> None:
            path = f"/api/plans/{plan_id}"
            assert c.get(path).json() == _unkept(srv, path)

        @invariant()
        def each_read_is_as_made_afresh(self) -> None:
            if not hasattr(self, "rid"):
                return
            path = f"/api/rounds/{self.rid}"
            kept = c.get(path).json()
            assert kept == _unkept(srv, path)

    Round.TestCase.settings = settings(
        max_examples=12,
        stateful_step_count=14,
        deadline=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )
    Round.TestCase().runTest()


def test_a_surveys_upload_shows_in_the_next_read_of_holes_kept_before_it(srv: Served) -> None:
    """The round read (its holes kept), an as-drilled survey uploaded: the next read gives the
    survey's e for the holes it measured, as a server with nothing kept does."""
    c, h = srv.as_("operator")
    plan = (ROOT / "plans" / "traelen.json").read_text()
    plan_id = c.post("/api/plans", files={"file": ("t.json", plan)}, headers=h).json()["id"]
    rid = c.post("/api/rounds", json={"plan_id": plan_id}, headers=h).json()["id"]
    drilled(srv, rid, HOLES)
    before = c.get(f"/api/rounds/{rid}").json()
    assert {x["e_source"] for x in before["holes"]} == {"rig-measured"}
    survey = (ROOT / "plans" / "traelen-as-drilled.json").read_bytes()
    r = c.post(f"/api/rounds/{rid}/as-drilled", files={"file": ("ad.json", survey)}, headers=h)
    assert r.status_code == 200, r.text
    after = c.get(f"/api/rounds/{rid}").json()
    assert {x["e_source"] for x in after["holes"]} == {"surveyed"}
    assert after == _unkept(srv, f"/api/rounds/{rid}")


def test_holes_answered_by_a_change_that_was_rolled_back_are_never_kept(srv: Served) -> None:
    """A change's answer is made before its commit; the commit fails (a full disk) and the
    change is rolled back. The next change then has the count the failed one had: its answer
    and every read after are of what was committed."""
    c, h = srv.as_("operator")
    plan = (ROOT / "plans" / "traelen.json").read_text()
    plan_id = c.post("/api/plans", files={"file": ("t.json", plan)}, headers=h).json()["id"]
    rid = c.post("/api/rounds", json={"plan_id": plan_id}, headers=h).json()["id"]
    path = f"/api/rounds/{rid}"
    c.get(path)
    full = [True]

    def disk_full(_session: Session) -> None:
        if full.pop() if full else False:
            raise OperationalError(
                "COMMIT", {}, sqlite3.OperationalError("database or disk is full")
            )

    event.listen(Session, "before_commit", disk_full)
    try:
        r = c.put(f"{path}/excluded", json={"holes": ["1"]}, headers=h)
    finally:
        event.remove(Session, "before_commit", disk_full)
    assert r.status_code == 507, r.text
    r = c.put(f"{path}/excluded", json={"holes": ["2"]}, headers=h)
    assert r.status_code == 200, r.text
    for answer in (r.json(), c.get(path).json()):
        assert [x["id"] for x in answer["holes"] if x["excluded"]] == ["2"]
    assert c.get(path).json() == _unkept(srv, path)


@given(
    steps=st.lists(
        st.tuples(st.sampled_from(["get", "put"]), st.integers(0, 5), st.integers(0, 2)),
        max_size=60,
    )
)
def test_kept_gives_back_only_the_newest_value_made_from_what_is_asked(
    steps: list[tuple[str, int, int]],
) -> None:
    """:class:`Kept` against a plain model: a value comes back only for its key, made from what
    equals what is asked; the least recently used key goes first beyond its size; a source
    changed after it was kept changes nothing kept."""
    kept: Kept[int, str] = Kept(3)
    model: dict[int, tuple[list[int], str]] = {}
    order: list[int] = []
    for i, (op, key, source) in enumerate(steps):
        made_from = [source]
        if op == "put":
            kept.put(key, f"v{i}", made_from)
            made_from.append(99)  # changed by its owner afterwards
            model[key] = ([source], f"v{i}")
        elif key in model:
            want = model[key][1] if model[key][0] == [source] else None
            assert kept.get(key, [source]) == want
        else:
            assert kept.get(key, [source]) is None
        if op == "put" or key in model:  # read or written: the most recent
            order = [k for k in order if k != key] + [key]
        while len(order) > 3:
            model.pop(order.pop(0))
