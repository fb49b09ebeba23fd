"""The server's database: SQLAlchemy 2 models, the engine, and migrations at start-up.

SQLite in the data directory by default; any SQLAlchemy URL (PostgreSQL) works. The schema is
owned by Alembic (``server/migrations``); :func:`open_database` upgrades to head before use.
Rows that record what happened (plans once used, events, audit) are never updated or deleted.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from sqlalchemy import (
    JSON,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
    create_engine,
    event,
    false,
    inspect,
    text,
)
from sqlalchemy.engine import Engine
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column, sessionmaker

T = TypeVar("T")
BUSY_TIMEOUT_S = 2.0
"""SQLite: how long a writer waits for another writer's lock before the database says locked."""
LOCK_TIMEOUT_S = 10.0
"""PostgreSQL: how long a change waits for another change of the same record (a round's check or
start holds it while the rig answers, a few seconds at most)."""


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """A timestamp that always comes back aware, in UTC: SQLite stores no zone and hands back
    naive datetimes, which would reach the API without their offset (not RFC 3339)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is not None and value.tzinfo is None:
            raise ValueError("naive datetime: store UTC-aware timestamps only")
        return value.astimezone(UTC) if value is not None else None

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class Base(DeclarativeBase):
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JSON, list[Any]: JSON}


class User(Base):
    __tablename__ = "users"
    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    password_hash: Mapped[str] = mapped_column(String(256))
    role: Mapped[str] = mapped_column(String(16))  # viewer | operator | admin
    must_change_password: Mapped[bool] = mapped_column(default=False)
    disabled: Mapped[bool] = mapped_column(default=False, server_default=false())
    """Set by an admin: no login, no session (the user's name stays on what they did)."""
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class LoginSession(Base):
    __tablename__ = "sessions"
    id: Mapped[int] = mapped_column(primary_key=True)
    token_hash: Mapped[str] = mapped_column(String(128), unique=True)
    csrf_token: Mapped[str] = mapped_column(String(64))
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    last_seen: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class PlanRow(Base):
    __tablename__ = "plans"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    filename: Mapped[str] = mapped_column(String(255))
    format: Mapped[str] = mapped_column(String(16))
    frame: Mapped[str] = mapped_column(String(8))
    n_holes: Mapped[int] = mapped_column(Integer)
    source: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
    """The file as uploaded, byte for byte (loaded only when read: up to 8 MiB)."""
    doc: Mapped[dict[str, Any]] = mapped_column(JSON, deferred=True)
    """The validated plan (JSON plan format). Loaded only when read: a round's every read
    fetches its plan's row, and decoding a 2000-hole plan's JSON there cost some 10 ms of the
    GIL (a round's plan comes validated from ``server.rounds.plan_of``'s cache)."""
    sha256: Mapped[str] = mapped_column(String(64))
    created_by: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class SurveyRow(Base):
    __tablename__ = "surveys"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    doc: Mapped[dict[str, Any]] = mapped_column(JSON)
    registration: Mapped[dict[str, Any]] = mapped_column(JSON)
    sha256: Mapped[str] = mapped_column(String(64))
    created_by: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class PlainText(TypeDecorator[str]):
    """A string column that stores a ``StrEnum`` member as its value, whatever the driver
    (psycopg dumps an ``Enum`` by its name)."""

    impl = String
    cache_ok = True

    def process_bind_param(self, value: Any, dialect: Any) -> str | None:
        return None if value is None else str(value)


class RoundRow(Base):
    __tablename__ = "rounds"
    id: Mapped[int] = mapped_column(primary_key=True)
    plan_id: Mapped[int] = mapped_column(ForeignKey("plans.id"))
    survey_id: Mapped[int | None] = mapped_column(ForeignKey("surveys.id"), nullable=True)
    rig_id: Mapped[str] = mapped_column(String(64))
    status: Mapped[str] = mapped_column(PlainText(16), default="created")
    """``server.rounds.RoundStatus``: created → checked → approved → running ⇄ paused →
    finished | aborted | fault | estop."""
    status_changes: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    """How often :attr:`status` has changed (:func:`_count_status_change`): a request that waits
    on the rig and then records over a status it saw knows whether the status moved meanwhile,
    also when it moved back (an e-stop, a resume, an e-stop again)."""
    excluded: Mapped[list[Any]] = mapped_column(JSON, default=list)
    check: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True, deferred=True)
    """The controller's answer to the check (``CheckReply``): for 2000 holes some 0.3 MB of JSON,
    so loaded only when read (decoding it held the GIL 8 ms, on every read of the round)."""
    check_digest: Mapped[str | None] = mapped_column(String(64), nullable=True)
    """What the check covered (``server.rounds.pinned_digest``), written with it: set exactly
    when :attr:`check` is, and known without loading it."""
    approved_by: Mapped[str | None] = mapped_column(String(64), nullable=True)
    approved_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    as_drilled: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True, deferred=True)
    holes_changes: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    """How often :attr:`check`, :attr:`excluded` or :attr:`as_drilled` has been written
    (:func:`_count_holes_change`): a server keeps the round's holes made until it changes
    (``server/api/rounds.py`` ``shown_holes``)."""
    as_drilled_source: Mapped[str | None] = mapped_column(String(64), nullable=True)
    created_by: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    last_state: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    drill_order: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    """The drilling order of the last approval: ``ids``, ``method``, ``move_s``,
    ``plan_order_move_s``, ``text`` (``controller.sequencing``); the start sends it."""
    check_order: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    """The drilling order the last check found for the holes it left to drill (the keys of
    :attr:`drill_order`, with the model and settings it was solved with), shown before the
    approval, which fixes it unless something it was solved with has changed."""
    tag: Mapped[str | None] = mapped_column(
        String(16), nullable=True, default=lambda: secrets.token_hex(4)
    )
    """32 random bits of this round's own: see :attr:`rig_round`. ``None`` for rounds made
    before tags."""

    @property
    def rig_round(self) -> str:
        """The id the controller knows this round by, ``R<id>-<tag>``: another console's (or an
        earlier database's) round ``R<id>`` is not it. (``R<id>`` for a round without a tag.)"""
        return f"R{self.id}-{self.tag}" if self.tag else f"R{self.id}"


@event.listens_for(RoundRow.status, "set")
def _count_status_change(rnd: RoundRow, value: str, old: Any, _initiator: Any) -> None:
    """Every write of a changed status, by whichever path, counts in ``status_changes``."""
    if value != old:
        rnd.status_changes = (rnd.status_changes or 0) + 1


@event.listens_for(RoundRow.check, "set")
@event.listens_for(RoundRow.excluded, "set")
@event.listens_for(RoundRow.as_drilled, "set")
def _count_holes_change(rnd: RoundRow, value: Any, old: Any, _initiator: Any) -> None:
    """Every write of what a stored round's holes are shown from counts in ``holes_changes``,
    in SQL (``holes_changes + 1``: two writers never both write the same count), whatever the
    value (an unloaded column's old value is not known)."""
    if inspect(rnd).persistent:
        rnd.holes_changes = RoundRow.holes_changes + 1


class FaceScanRow(Base):
    """A face scan uploaded for a round, kept as it came; the newest is the round's."""

    __tablename__ = "face_scans"
    id: Mapped[int] = mapped_column(primary_key=True)
    round_id: Mapped[int] = mapped_column(ForeignKey("rounds.id"), index=True)
    filename: Mapped[str] = mapped_column(String(200))
    frame: Mapped[str] = mapped_column(String(16))
    """``rig`` (the points are in the rig frame) or ``scanner`` (the survey scanner's own frame,
    brought into the rig's by the round's survey: ``T_rig_scan``)."""
    n_points: Mapped[int] = mapped_column(Integer)
    holes: Mapped[dict[str, Any]] = mapped_column(JSON)
    """Per hole id, what the scan says on its axis: ``rock_along_m``, ``slope_deg`` (or null)."""
    source: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
    """The file as it came (up to 15 MiB): loaded only when asked for, never by a round's view."""
    sha256: Mapped[str] = mapped_column(String(64))
    created_by: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class AsDrilledRow(Base):
    """An as-drilled survey uploaded for a round, kept as it came; the newest is the round's
    (``RoundRow.as_drilled``): a second upload does not lose the first."""

    __tablename__ = "as_drilled_uploads"
    id: Mapped[int] = mapped_column(primary_key=True)
    round_id: Mapped[int] = mapped_column(ForeignKey("rounds.id"), index=True)
    filename: Mapped[str] = mapped_column(String(200))
    doc: Mapped[dict[str, Any]] = mapped_column(JSON)
    """The survey as read (``AsDrilled``, JSON)."""
    source: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)
    """The file as it came (up to 8 MiB): loaded only when asked for."""
    sha256: Mapped[str] = mapped_column(String(64))
    created_by: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class EventRow(Base):
    __tablename__ = "events"
    __table_args__ = (UniqueConstraint("rig_id", "boot", "seq"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    round_id: Mapped[int | None] = mapped_column(ForeignKey("rounds.id"), nullable=True)
    rig_id: Mapped[str] = mapped_column(String(64))
    boot: Mapped[str] = mapped_column(String(64))
    seq: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(PlainText(32))
    t_s: Mapped[float] = mapped_column(Float)
    data: Mapped[dict[str, Any]] = mapped_column(JSON)
    received_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class AuditRow(Base):
    __tablename__ = "audit"
    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    username: Mapped[str] = mapped_column(String(64))
    action: Mapped[str] = mapped_column(String(32))
    round_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    detail: Mapped[str] = mapped_column(Text, default="")


class Database:
    def __init__(self, url: str) -> None:
        self.url = url
        kwargs: dict[str, Any] = {}
        if url.startswith("sqlite"):
            # short: a writer waits at most this long for another's lock, then the unit of
            # work is retried (``run``) or refused (503), never a request held for 15 s
            kwargs["connect_args"] = {"check_same_thread": False, "timeout": BUSY_TIMEOUT_S}
        self.engine: Engine = create_engine(url, **kwargs)
        if url.startswith("sqlite"):
            event.listen(self.engine, "connect", _sqlite_pragmas)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)

    @contextmanager
    def session(self) -> Iterator[Session]:
        """One unit of work: committed if the block finishes, rolled back if it raises."""
        s = self._sessions()
        try:
            yield s
            s.commit()
        except BaseException:
            s.rollback()
            raise
        finally:
            try:
                s.close()
            finally:
                _release_holds(s)

    def run(self, work: Callable[[Session], T], attempts: int = 5) -> T:
        """``work`` as one unit of work, retried on a fresh session while SQLite says the
        database is locked (``attempts`` tries, backing off 50, 100, 200 … ms, at most 1 s).
        ``work`` must be safe to repeat: nothing of a failed try was committed."""
        for i in range(attempts):
            try:
                with self.session() as s:
                    return work(s)
            except OperationalError as exc:
                if i == attempts - 1 or not lock_busy(exc):
                    raise
                time.sleep(min(0.05 * 2**i, 1.0))
        raise AssertionError("unreachable")


CHANGE_LOCKS = {"users": 7_201, "rounds": 7_202}
"""PostgreSQL's advisory lock class per kind of record :func:`lock_for_change` guards."""

_HOLDS: dict[tuple[str, str, int], threading.Lock] = {}
_HOLDS_GUARD = threading.Lock()
HELD = "jumbo.held"
"""``Session.info`` key: the records whose in-process hold the session has, released when it
closes (:meth:`Database.session`)."""


class HeldElsewhereError(OperationalError):
    """A record another request of this server has kept for :data:`LOCK_TIMEOUT_S` (the request's
    503, as for a locked database: nothing changed)."""

    def __init__(self, what: str, key: int) -> None:
        why = f"locked: {what} {key} is being changed by another request of this server"
        super().__init__(f"hold {what} {key}", None, TimeoutError(why))


def lock_for_change(
    db: Session, what: str, key: int = 0, hold: bool = False, timeout_s: float = LOCK_TIMEOUT_S
) -> None:
    """Make this unit of work the only one changing ``what`` ("users"; "rounds" with the round's
    id as ``key``) until it ends. Take it before reading what a check needs (the last admin,
    a name taken, a round's state and exclusions), or two requests at once both pass the check,
    or the later one's write undoes the earlier one's.

    Two locks, taken in this order:

    - with ``hold``: this process's lock of the record, kept until the session closes, through
      :func:`away_from_database` too (a request that waits on a rig's answer keeps the round
      its own meanwhile). Every request that changes a round takes it, before it writes
      anything: a hold is never waited for with the database's write lock in hand. The
      rig-event worker does not: it must never wait on a rig's answer.
    - the database's. SQLite reads in autocommit until a write, so ``FOR UPDATE`` means nothing
      there: an empty ``UPDATE`` takes its one write lock (other writers wait, up to
      :data:`BUSY_TIMEOUT_S`). PostgreSQL: a transaction-scoped advisory lock per ``what`` and
      ``key`` (another round's changes do not wait), waited for at most ``timeout_s``
      (:data:`LOCK_TIMEOUT_S`; then an error: the request's 503, nothing changed). The hold is
      waited for :data:`LOCK_TIMEOUT_S`, SQLite's write lock :data:`BUSY_TIMEOUT_S`, whatever
      ``timeout_s`` says: requests keep SQLite's lock only briefly (they commit it away while
      their rig answers)."""
    if hold:
        held: set[tuple[str, str, int]] = db.info.setdefault(HELD, set())
        record = (str(db.get_bind().engine.url), what, key)
        if record not in held:
            with _HOLDS_GUARD:
                lock = _HOLDS.setdefault(record, threading.Lock())
            if not lock.acquire(timeout=LOCK_TIMEOUT_S):
                raise HeldElsewhereError(what, key)
            held.add(record)
    if db.get_bind().dialect.name == "sqlite":
        db.execute(text("UPDATE users SET id = id WHERE 0"))
    else:
        db.execute(text(f"SET LOCAL lock_timeout = '{max(int(timeout_s * 1000), 1)}ms'"))
        db.execute(
            text("SELECT pg_advisory_xact_lock(:k, :n)"), {"k": CHANGE_LOCKS[what], "n": key}
        )


def away_from_database(db: Session) -> None:
    """Before a wait on something slow (the rig's answer to a check, a start, a resume) in a
    unit of work that has written nothing yet. SQLite: commit now, letting other writers (the
    rig's events, logins) have its one write lock meanwhile; the in-process holds stay, so no
    other request of this server changes the record. PostgreSQL: nothing, its lock holds only
    this record. Take :func:`lock_for_change` again after the wait, and read the record again."""
    assert not (db.new or db.dirty or db.deleted), "away_from_database with changes pending"
    if db.get_bind().dialect.name == "sqlite":
        db.commit()


def lock_again(db: Session, what: str, key: int, attempts: int = 5) -> None:
    """:func:`lock_for_change` after :func:`away_from_database`, with :meth:`Database.run`'s
    patience with a locked SQLite database (the rig has acted by then: what it did must be
    recorded, not refused with a 503). Another request's hold is waited for once
    (:data:`LOCK_TIMEOUT_S`), not again on each attempt."""
    for i in range(attempts):
        try:
            lock_for_change(db, what, key, hold=True)
            return
        except OperationalError as exc:
            if i == attempts - 1 or not lock_busy(exc) or isinstance(exc, HeldElsewhereError):
                raise
            db.rollback()
            time.sleep(min(0.05 * 2**i, 1.0))


def lock_busy(exc: OperationalError) -> bool:
    """A lock another unit of work holds: SQLite's "database is locked", PostgreSQL's lock
    timeout (SQLSTATE 55P03: "canceling statement due to lock timeout"), this process's hold."""
    text = str(exc.orig or exc).lower()
    return "locked" in text or "lock timeout" in text


def _release_holds(db: Session) -> None:
    for record in db.info.pop(HELD, ()):
        _HOLDS[record].release()


def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
    """Per connection. (WAL is set once, in :func:`open_database`: switching the journal mode
    needs the file to itself, which a second connection opening at the same time denies.)"""
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA synchronous=FULL")  # an accepted event survives a power cut
    cur.execute("PRAGMA foreign_keys=ON")
    cur.close()


def upgrade(url: str) -> None:
    """Bring the schema to Alembic's head."""
    from alembic import command
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(Path(__file__).parent / "migrations"))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    command.upgrade(cfg, "head")


def open_database(url: str) -> Database:
    if url.startswith("sqlite:///"):
        Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    upgrade(url)
    db = Database(url)
    if url.startswith("sqlite"):
        with db.engine.connect() as conn:  # alone, before any other connection exists
            conn.exec_driver_sql("PRAGMA journal_mode=WAL")  # readers never block the writer
    return db
