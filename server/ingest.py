"""What the server does with what the rigs say: store every event once, follow each round's
status from the controller's phase, import the simulated scanner's as-drilled survey when a round
on a simulated rig finishes, and forward all of it to the live view."""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING

from sqlalchemy import select
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session

from controller import wire
from controller.errors import JumboError
from controller.plans import load_plan
from controller.plans.asdrilled import validate_as_drilled
from controller.wire import EventKind
from server.db import LOCK_TIMEOUT_S, PlanRow, RoundRow, SurveyRow, lock_busy, lock_for_change
from server.deps import AppContext
from server.rounds import (
    STOP_PHASES,
    RoundStatus,
    apply_state,
    plan_in_rig,
    round_of_controller_id,
    started_here,
    status_disagrees,
    store_event,
)

if TYPE_CHECKING:
    from server.link import RigHub

log = logging.getLogger("jumbo.server")


FOLLOW_AGAIN_S = 1.0
"""A round's status is checked against its rig's phase at least this often, not only when the
phase changes: a command's record written out of the rig's order (a pause that reached the rig
before a resume, recorded after it), or a follow the database refused while busy, is set right
within a second of the rig's next state."""


FOLLOW_LOCK_TIMEOUT_S = 0.5
"""How long a follow waits for its round's lock on PostgreSQL. A start or a resume keeps it while
its rig answers (up to about 7 s), and the one event worker serves every rig: a follow that
waited that long held back every rig's events. It gives up instead; the next state follows
within :data:`FOLLOW_AGAIN_S`, and a stop it gave up on is noted for the start or resume
(``AppContext.stops_not_followed``), which then writes no ``running`` over it. (SQLite: those
requests commit its lock away while their rig answers; a follow waits at most its busy
timeout. A finish and an e-stop's record wait, with :meth:`Database.run`'s patience: they must
be written.)"""


NO_ROUNDS = frozenset({EventKind.POSE_HELD, EventKind.CALIBRATION_ENDED})
"""A calibration's events (``jumbo calibrate --processes``): of no round, whichever is current."""


class Ingest:
    def __init__(self, ctx: AppContext) -> None:
        self.ctx = ctx
        self._phase: dict[str, tuple[str | None, str]] = {}
        self._followed: dict[str, float] = {}
        """rig → the monotonic time of its last follow (:data:`FOLLOW_AGAIN_S`)."""
        self._sent: dict[tuple[str, str], bool | float] = {}
        """(the controller's round id, rig) → ``True`` once this server is known to have sent that round to that
        rig, else the monotonic time to ask the database again."""

    # on the hub's worker thread, in arrival order
    def on_event(self, ev: wire.Event) -> None:
        name = ev.data.get("round")
        named = round_of_controller_id(name)
        if ev.kind in NO_ROUNDS:
            named, name = None, None  # kept as the rig's, under no round
        elif named is None:
            named, name = self._current_round(ev.rig_id)

        def store(db: Session) -> tuple[int, int | None] | None:
            rid = started_here(db, named, ev.rig_id, name)
            if named is not None and rid is None:
                log.warning(
                    "rig %s: event %s names round %s, which this server did not send it; "
                    "kept as the rig's event, under no round",
                    ev.rig_id,
                    ev.kind,
                    named,
                )
            row = store_event(db, rid, ev)
            if row is None:
                return None  # seen before (a replayed sample)
            if rid is not None and ev.kind == EventKind.ROUND_FINISHED:
                rnd = _round_to_change(db, rid)
                if rnd is not None:
                    rnd.status = RoundStatus.FINISHED
                    self._import_sim_survey(db, rnd)
            db.flush()
            return row.id, rid

        stored = self.ctx.db.run(store)  # a locked database is waited out, not the event lost
        if stored is None:
            return
        event_id, rid = stored
        if rid is not None and self.ctx.live is not None:
            self.ctx.live.publish(
                rid,
                {
                    "type": "event",
                    "id": event_id,
                    "kind": ev.kind,
                    "t_s": ev.t_s,
                    "data": ev.data,
                },
            )

    # on the hub's worker thread, when a rig appears
    def catch_up(self, hub: RigHub, rig_id: str) -> None:
        """Ask the rig for every event after the last one stored from it; store what is new.
        So a server that was down, or a link that was cut, loses no event the controller
        still holds (its last 20 000, this boot; earlier boots are in its journal)."""
        from server.db import EventRow

        with self.ctx.db.session() as db:
            last = db.scalars(
                select(EventRow).where(EventRow.rig_id == rig_id).order_by(EventRow.id.desc())
            ).first()
            after = {"boot": last.boot, "after_seq": last.seq} if last else {}
        reply = hub.command(rig_id, "events", after, timeout_s=5.0)
        if not reply.ok:
            log.warning("rig %s: could not fetch missed events: %s", rig_id, reply.reason)
            return
        for doc in reply.data.get("events", []):
            try:
                ev = wire.Event.model_validate(doc)
            except ValueError as exc:
                log.warning("rig %s: a missed event was refused: %s", rig_id, exc)
                continue
            if ev.rig_id != rig_id:  # a rig answers for itself only
                log.warning("rig %s: a missed event of rig %r was refused", rig_id, ev.rig_id)
                continue
            self.on_event(ev)

    def rig_offline(self, rig_id: str) -> None:
        """The controller is gone (its liveliness token went): the machine stops on its own
        once the controller's CAN heartbeat stops, and a controller that comes back restores its
        round paused, so the round is paused now, as the operator will find it."""
        with self.ctx.db.session() as db:
            running = db.scalars(
                select(RoundRow.id).where(
                    RoundRow.rig_id == rig_id, RoundRow.status == RoundStatus.RUNNING
                )
            ).all()
            ids = []
            for rid in sorted(running):
                rnd = _round_to_change(db, rid)
                if rnd is not None and rnd.status == RoundStatus.RUNNING:
                    rnd.status = RoundStatus.PAUSED
                    ids.append(rid)
        if self.ctx.live is not None:
            for rid in ids:
                self.ctx.live.publish(rid, {"type": "status", "status": RoundStatus.PAUSED})
        self._phase.pop(rig_id, None)

    # on a Zenoh thread: memory only; database work is deferred to the worker
    def on_state(self, st: wire.State) -> None:
        rid, name = round_of_controller_id(st.round_id), st.round_id
        if rid is None or name is None:
            return
        # The live view shows a rig's state under a round only if this server sent that round
        # to that rig (as events are filed, started_here): a rig running another console's
        # R<id> never shows as ours. Learned once per (round, rig) on the worker.
        sent = self._sent.get((name, st.rig_id), 0.0)
        if sent is not True and time.monotonic() >= sent and self.ctx.hub is not None:
            self._sent[(name, st.rig_id)] = time.monotonic() + 2.0  # asked; again in 2 s if not
            self.ctx.hub.defer(lambda: self._learn_sent(rid, st))
        doc = st.model_dump(mode="json")  # once per state, for the live view and the follow
        if sent is True and self.ctx.live is not None:
            self.ctx.live.publish(rid, {"type": "state", "state": doc})
        key = (st.round_id, st.phase)
        now = time.monotonic()
        changed = self._phase.get(st.rig_id) != key
        due = now - self._followed.get(st.rig_id, -math.inf) >= FOLLOW_AGAIN_S
        if (changed or due) and self.ctx.hub is not None:
            self._phase[st.rig_id], self._followed[st.rig_id] = key, now
            self.ctx.hub.defer(lambda: self._follow(rid, st, doc, changed, now))

    def _learn_sent(self, rid: int, st: wire.State) -> None:
        """On the worker: whether round ``rid`` was sent to ``st``'s rig; if so, ``st`` goes out
        (before later states may: they wait for the answer)."""
        with self.ctx.db.session() as db:
            sent = started_here(db, rid, st.rig_id, st.round_id) is not None
        if sent:
            if self.ctx.live is not None:
                self.ctx.live.publish(rid, {"type": "state", "state": st.model_dump(mode="json")})
            self._sent[(str(st.round_id), st.rig_id)] = True

    def _follow(
        self, rid: int, st: wire.State, doc: dict[str, object], changed: bool, heard_s: float
    ) -> None:
        """The round's status from the rig's phase: on a new phase, and again every
        :data:`FOLLOW_AGAIN_S` if the status disagrees with it (read first: a round that
        agrees, a finished one, is not written every second). Dropped when it is stale: if the
        rig has since gone on to another phase of the round (IDLE says nothing), or the state
        was heard (``heard_s``, monotonic) before the rig answered a command the server then
        recorded (``AppContext.answered_at``). Run after an operator's record of a pause or a
        resume, such a state would write over it; the rig's next state is followed instead."""
        latest = self.ctx.hub.states.get(st.rig_id) if self.ctx.hub is not None else None
        if (
            latest is not None
            and latest.round_id == st.round_id
            and latest.phase not in (st.phase, "IDLE")
        ):
            return
        if heard_s < self.ctx.answered_at.get(rid, -math.inf):
            self._phase.pop(st.rig_id, None)  # the next state is followed as a new phase
            return
        with self.ctx.db.session() as db:
            sent = started_here(db, rid, st.rig_id, st.round_id)
            if sent is None:
                return
            if not changed:
                seen = db.get(RoundRow, sent)
                if seen is None or not status_disagrees(seen, st.phase):
                    return
            try:
                rnd = _round_to_change(db, sent, FOLLOW_LOCK_TIMEOUT_S)
            except OperationalError as exc:
                if not lock_busy(exc):
                    raise
                db.rollback()  # the round is being changed: followed at the rig's next state
                if st.phase in STOP_PHASES:  # a start or resume waiting on the rig must know
                    missed = self.ctx.stops_not_followed
                    missed[sent] = missed.get(sent, 0) + 1
                return
            if rnd is not None and apply_state(rnd, st.phase, doc) and self.ctx.live is not None:
                self.ctx.live.publish(rid, {"type": "status", "status": rnd.status})

    def _current_round(self, rig_id: str) -> tuple[int | None, str | None]:
        """The round an event that names none belongs to, and the controller's name of it (when
        the rig's state gives one): the rig's current round, else this server's running one."""
        st = self.ctx.hub.states.get(rig_id) if self.ctx.hub is not None else None
        rid = round_of_controller_id(st.round_id) if st else None
        if st is not None and rid is not None:
            return rid, st.round_id
        if st is not None and st.round_id is not None:
            return None, None  # the rig is on a round of another console's naming: not ours
        with self.ctx.db.session() as db:
            return db.scalar(
                select(RoundRow.id)
                .where(
                    RoundRow.rig_id == rig_id,
                    RoundRow.status.in_((RoundStatus.RUNNING, RoundStatus.PAUSED)),
                )
                .order_by(RoundRow.id.desc())
            ), None

    def _import_sim_survey(self, db: Session, rnd: RoundRow) -> None:
        """The simulated scanner's survey, when the simulator built its rock from this round's
        plan (same hole ids and collars in the rig frame); otherwise the report stays on the
        controller's own estimate."""
        path = self.ctx.settings.sim_as_drilled.get(rnd.rig_id)
        face = self.ctx.settings.face_plan
        if path is None or face is None or not Path(path).exists():
            return
        plan_row = db.get(PlanRow, rnd.plan_id)
        survey = db.get(SurveyRow, rnd.survey_id) if rnd.survey_id else None
        assert plan_row is not None
        try:
            ours = plan_in_rig(self.ctx.rig, plan_row, survey)
            if {h.id: h.collar for h in ours.holes} != {
                h.id: h.collar for h in load_plan(face).holes
            }:
                return
            doc = validate_as_drilled(json.loads(Path(path).read_text("utf-8")), str(path))
            rnd.as_drilled = doc.model_dump(mode="json", exclude_none=True)
            rnd.as_drilled_source = "simulated scanner (the simulator's truth)"
        except (OSError, ValueError, JumboError) as exc:
            log.warning("round %s: simulated survey not imported: %s", rnd.id, exc)


def _round_to_change(
    db: Session, round_id: int, timeout_s: float = LOCK_TIMEOUT_S
) -> RoundRow | None:
    """The round as of now, under its database lock (:func:`~server.db.lock_for_change`, without
    the requests' in-process hold: the worker never waits on a rig's answer), so an operator's
    pause recorded at the same moment cannot write over the rig's ``finished``, nor this over
    theirs. Requests hold the lock only briefly on SQLite; on PostgreSQL a start or resume of
    the same round holds it while its rig answers."""
    lock_for_change(db, "rounds", round_id, timeout_s=timeout_s)
    return db.get(RoundRow, round_id, populate_existing=True)
