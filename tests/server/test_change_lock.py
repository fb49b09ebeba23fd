"""``server.db.lock_for_change`` on both databases: a second change of the same record waits for
the first one's commit and then reads what it wrote; on PostgreSQL another round does not
wait. (The races it settles, through the API: tests/server/test_users.py.)"""

from __future__ import annotations

import threading
import time

from sqlalchemy import select

from server.db import RoundRow, User, lock_for_change, open_database
from tests.server_fixtures import PASSWORD


def _two_changes(url: str, first_key: int, second_key: int) -> tuple[float, str]:
    """The first change holds the lock 0.6 s, then renames a user; the second takes the lock
    (another key, or the same) and reads the name. (seconds it waited, the name it read)"""
    from server.auth import add_user

    db = open_database(url)
    with db.session() as s:
        add_user(s, "ola", PASSWORD, "viewer")
    holding = threading.Event()

    def first() -> None:
        with db.session() as s:
            lock_for_change(s, "rounds", first_key)
            holding.set()
            time.sleep(0.6)
            s.scalars(select(User).where(User.username == "ola")).one().role = "operator"

    t = threading.Thread(target=first)
    t.start()
    assert holding.wait(10)
    t0 = time.monotonic()
    with db.session() as s:
        lock_for_change(s, "rounds", second_key)
        waited = time.monotonic() - t0
        role = s.scalars(select(User.role).where(User.username == "ola")).one()
    t.join()
    db.engine.dispose()
    return waited, role


def test_a_change_of_the_same_round_waits_and_then_sees_the_first(database_url: str) -> None:
    waited, role = _two_changes(database_url, 1, 1)
    assert waited >= 0.5, waited
    assert role == "operator"


def test_another_round_waits_only_where_the_database_has_one_writer(database_url: str) -> None:
    """PostgreSQL: a lock per round, so a pause on one rig never queues behind another rig's
    check. SQLite has one writer for the whole file, whatever the key."""
    waited, _ = _two_changes(database_url, 1, 2)
    if database_url.startswith("sqlite"):
        assert waited >= 0.5, waited
    else:
        assert waited < 0.4, waited


def test_the_lock_is_the_transactions_own(database_url: str) -> None:
    """Released at commit and at rollback: the next change does not wait."""
    db = open_database(database_url)
    try:
        with db.session() as s:
            lock_for_change(s, "users")
        try:
            with db.session() as s:
                lock_for_change(s, "users")
                raise RuntimeError("the request failed")
        except RuntimeError:
            pass
        t0 = time.monotonic()
        with db.session() as s:
            lock_for_change(s, "users")
            assert s.scalars(select(RoundRow)).all() == []
        assert time.monotonic() - t0 < 0.3
    finally:
        db.engine.dispose()
