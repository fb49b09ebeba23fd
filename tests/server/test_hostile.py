"""Hostile input against the server: every file in ``tests/server/hostile/`` and a list of bad requests.
Each gets a clear 4xx (a ``detail`` that says what is wrong), nothing is stored, and the server
keeps serving. Files are sent where their name says: ``plan-*`` as a plan upload, ``survey-*``
as a survey, ``asdrilled-*`` as round 1's as-drilled survey."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from server.db import AsDrilledRow, AuditRow, EventRow, PlanRow, RoundRow, SurveyRow
from tests.server_fixtures import PASSWORD, Served, serve, stored

ROOT = Path(__file__).resolve().parents[2]
CORPUS = sorted((Path(__file__).parent / "hostile").iterdir())
TABLES = (PlanRow, SurveyRow, RoundRow, EventRow, AuditRow, AsDrilledRow)


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def srv(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Served]:
    """One server for the whole corpus (the point: it keeps serving), on SQLite and on
    PostgreSQL, with one good plan and round so that round-level requests have something to hit."""
    url = None
    if request.param == "postgresql":
        from tests.postgres import reset

        url = request.getfixturevalue("postgres_url")
        reset(url)
    extra = {"database_url": url} if url else {}
    for s in serve(tmp_path_factory.mktemp("hostile"), **extra):
        c, h = s.as_("operator")
        plan = (ROOT / "plans" / "traelen.json").read_bytes()
        assert c.post("/api/plans", files={"file": ("t.json", plan)}, headers=h).status_code == 201
        assert c.post("/api/rounds", json={"plan_id": 1}, headers=h).status_code == 201
        yield s


def _counts(srv: Served) -> tuple[Any, ...]:
    """Every stored row of every table a request could change (``stored``)."""
    return stored(srv, TABLES)


def _still_serving(srv: Served) -> None:
    c, _ = srv.as_("viewer")
    assert c.get("/api/plans").status_code == 200
    assert c.get("/api/rounds/1").json()["status"] == "created"


def test_the_corpus_is_big_enough() -> None:
    assert len(CORPUS) >= 40


@pytest.mark.parametrize("path", CORPUS, ids=[p.name for p in CORPUS])
def test_a_bad_file_is_refused_and_nothing_is_stored(srv: Served, path: Path) -> None:
    c, h = srv.as_("operator")
    before = _counts(srv)
    raw = path.read_bytes()
    if path.name.startswith("plan-"):
        r = c.post("/api/plans", files={"file": (path.name, raw)}, headers=h)
    elif path.name.startswith("survey-"):
        r = c.post("/api/surveys", content=raw, headers=h | {"content-type": "application/json"})
    else:
        r = c.post("/api/rounds/1/as-drilled", files={"file": (path.name, raw)}, headers=h)
    assert 400 <= r.status_code < 500, (r.status_code, r.text[:500])
    body = r.json()
    assert body["detail"], body
    if r.status_code == 422 and "problems" in body:
        assert body["problems"] and all(p["message"] for p in body["problems"])
    assert _counts(srv) == before
    _still_serving(srv)


BAD_REQUESTS = [
    ("POST", "/api/rounds", {"plan_id": 999}, 422, "no plan 999"),
    ("POST", "/api/rounds", {"plan_id": 1, "survey_id": 999}, 422, "no survey 999"),
    ("POST", "/api/rounds", {"plan_id": 1, "rig_id": "r2"}, 422, "no rig 'r2'"),
    ("POST", "/api/rounds", {"plan_id": "abc"}, 422, "plan_id"),
    ("POST", "/api/rounds", {"plan_id": 1, "rig_id": "x" * 500}, 422, "rig_id"),
    ("POST", "/api/rounds/999/start", None, 404, "no round 999"),
    ("POST", "/api/rounds/999/pause", None, 404, "no round 999"),
    ("POST", "/api/rounds/999/estop", None, 404, "no round 999"),
    ("POST", "/api/rounds/1/resume", None, 409, "nothing to resume"),
    ("POST", "/api/rounds/1/start", None, 409, "approve it first"),
    ("PUT", "/api/rounds/1/excluded", {"holes": ["nope"]}, 422, "no hole(s) nope"),
    ("PUT", "/api/rounds/1/excluded", {"holes": [str(i) for i in range(6000)]}, 422, "holes"),
    (
        "PUT",
        "/api/rounds/1/excluded",
        {"holes": ["1", "2", "3", "4", "5", "6", "7"]},
        422,
        "nothing left",
    ),
    ("POST", "/api/rigs/r9/estop", None, 404, "no rig 'r9'"),
    ("GET", "/api/surveys/1/uncertainty?plan_id=999", None, 404, "no survey 1"),
    ("GET", "/api/rounds/1/report?format=pdf", None, 422, "format"),
    ("GET", "/api/rounds/1/report", None, 409, "no drilled hole"),
    ("POST", "/api/auth/login", {"username": "x" * 10_000, "password": "y"}, 422, "username"),
    (
        "POST",
        "/api/auth/users",
        {"username": "a b", "password": "x" * 12, "role": "admin"},
        403,
        "admin",
    ),
    ("POST", "/api/plans", None, 422, "file"),
    # a field as JSON gives its type, and no field a route does not know
    ("POST", "/api/rounds", {"plan_id": True}, 422, "plan_id"),
    ("POST", "/api/rounds", {"plan_id": "1"}, 422, "plan_id"),
    ("POST", "/api/rounds", {"plan_id": 1.0}, 422, "plan_id"),
    ("POST", "/api/rounds", {"plan_id": 1, "colour": "red"}, 422, "colour"),
    ("PUT", "/api/rounds/1/excluded", {"holes": [1]}, 422, "holes"),
    ("PUT", "/api/rounds/1/excluded", {"holes": [], "all": True}, 422, "all"),
    # an id in a URL as the server writes one (int() read 1_0 as 10, +1, 01 and " 1" as 1)
    ("GET", "/api/rounds/1_0", None, 422, "an id is digits"),
    ("GET", "/api/rounds/+1", None, 422, "an id is digits"),
    ("GET", "/api/rounds/01", None, 422, "an id is digits"),
    ("GET", "/api/rounds/%201", None, 422, "an id is digits"),
    ("GET", "/api/plans/\u0661", None, 422, "an id is digits"),
    ("GET", "/api/rounds/1/events?after=01", None, 422, "a count is digits"),
    ("GET", "/api/rounds/1/events?after=1_0", None, 422, "a count is digits"),
    ("GET", "/api/rounds/1/events?after=%2B0", None, 422, "a count is digits"),
]


@pytest.mark.parametrize(
    ("method", "path", "body", "status", "says"),
    BAD_REQUESTS,
    ids=[f"{m} {p} {s}" for m, p, _, s, _ in BAD_REQUESTS],
)
def test_a_bad_request_is_refused_and_nothing_changes(
    srv: Served, method: str, path: str, body: object, status: int, says: str
) -> None:
    c, h = srv.as_("operator")
    before = _counts(srv)
    r = c.request(method, path, json=body, headers=h)
    assert r.status_code == status, r.text[:300]
    assert says in r.text
    assert _counts(srv) == before
    _still_serving(srv)


def test_hundreds_of_megabytes_are_refused_before_they_are_read(srv: Served) -> None:
    c, h = srv.as_("operator")
    before = _counts(srv)
    size = 300 * 1024 * 1024
    sent = 0

    def body() -> Iterator[bytes]:
        nonlocal sent
        chunk = b"x" * (1024 * 1024)
        for _ in range(size // len(chunk)):
            sent += len(chunk)
            yield chunk

    r = c.post(
        "/api/plans",
        content=body(),
        headers=h
        | {"content-type": "multipart/form-data; boundary=b", "content-length": str(size)},
    )
    assert r.status_code == 413 and "larger than 16 MiB" in r.json()["detail"]
    assert sent < size  # refused on the header, not after reading 300 MB
    # streamed without a length: cut off after the limit
    r = c.post(
        "/api/plans",
        content=body(),
        headers=h | {"content-type": "multipart/form-data; boundary=b"},
    )
    assert r.status_code == 413 and "larger than 16 MiB" in r.json()["detail"]
    assert _counts(srv) == before
    _still_serving(srv)


@pytest.mark.parametrize(
    "method, path",
    [
        ("POST", "/api/auth/login"),
        ("POST", "/api/auth/password"),
        ("POST", "/api/auth/users"),
        ("PATCH", "/api/auth/users/admin"),
        ("POST", "/api/rounds"),
        ("POST", "/api/rigs/r1/estop"),
    ],
)
def test_a_json_body_over_64_kib_is_refused_before_it_is_decoded(
    srv: Served, method: str, path: str
) -> None:
    """FastAPI decodes a JSON body on the event loop before the login is checked: 13 MiB from a
    client with no login held an e-stop 0.3-1.2 s (bench/bench_estop.py). Only the upload routes
    take big bodies; any other request's is refused over 64 KiB, logged in or not, declared or
    streamed, and nothing changes."""
    from fastapi.testclient import TestClient

    before = _counts(srv)
    big = b"[" + b"0," * (40 * 1024) + b"0]"  # 80 KiB
    c, h = srv.as_("operator")
    with TestClient(srv.app) as anon:
        for client, headers in ((anon, {}), (c, h)):
            r = client.request(
                method, path, content=big, headers=headers | {"content-type": "application/json"}
            )
            assert r.status_code == 413, (r.status_code, r.text)
            assert "larger than 64 KiB" in r.json()["detail"]
            streamed = client.request(
                method,
                path,
                content=iter([big[:50_000], big[50_000:]]),  # no Content-Length
                headers=headers | {"content-type": "application/json"},
            )
            # cut off at 64 KiB where the route reads a body, as the 413 it is (FastAPI made
            # any error met reading a body a 400); the e-stop's reads none
            if "estop" in path:
                assert streamed.status_code not in (400, 413), streamed.text
            else:
                assert streamed.status_code == 413, streamed.text
                assert "larger than 64 KiB" in streamed.json()["detail"]
        small = anon.request(
            method, path, content=b"[0]", headers={"content-type": "application/json"}
        )
        assert small.status_code != 413  # under the limit: refused for what it is
    assert _counts(srv) == before
    _still_serving(srv)


REPEATED_KEYS = [
    (
        "POST",
        "/api/auth/login",
        b'{"username": "admin", "username": "x", "password": "y"}',
        "username",
    ),
    ("POST", "/api/rounds", b'{"plan_id": 1, "plan_id": 2}', "plan_id"),
    ("POST", "/api/rounds", b'{"plan_id": 1, "rig_id": "r1", "rig_id": "r2"}', "rig_id"),
    ("PUT", "/api/rounds/1/excluded", b'{"holes": ["1"], "holes": ["2"]}', "holes"),
    (
        "POST",
        "/api/auth/users",
        b'{"username": "u1", "role": "viewer", "role": "admin"}',
        "role",
    ),
    ("POST", "/api/surveys", b'{"targets": [{"name": "a", "name": "b"}]}', "name"),
]


@pytest.mark.parametrize(
    ("method", "path", "raw", "key"),
    REPEATED_KEYS,
    ids=[f"{m} {p} {k}" for m, p, _, k in REPEATED_KEYS],
)
def test_a_key_given_twice_in_a_json_body_is_refused_naming_it(
    srv: Served, method: str, path: str, raw: bytes, key: str
) -> None:
    """Python's ``json`` keeps the last of two: ``{"role": "viewer", "role": "admin"}`` would be
    an admin. Every route refuses it (422, naming the key), nested or not, before anything acts,
    and nothing changes."""
    c, h = srv.as_("admin" if "users" in path else "operator")
    before = _counts(srv)
    r = c.request(method, path, content=raw, headers=h | {"content-type": "application/json"})
    assert r.status_code == 422, (r.status_code, r.text)
    # in the detail, or (a survey, read by its own parser) in its problems
    assert f'the key \\"{key}\\" is given twice in one object' in r.text, r.text
    assert _counts(srv) == before
    _still_serving(srv)


RAW_BODIES = [
    ("POST", "/api/auth/login", b"[" * 1000, "JSON nested too deeply"),  # a 500, as text
    ("POST", "/api/rounds", b'{"plan_id": ' * 5000, "JSON nested too deeply"),
    ("PUT", "/api/rounds/1/excluded", b"[" * 100_000, "nested too deeply"),  # its own decoding
    ("POST", "/api/rounds", b'{"plan_id": 1,', "(body): not valid JSON"),  # the field was "13"
    ("POST", "/api/auth/login", b"\xff\xfe", "(body): not valid JSON"),
]


@pytest.mark.parametrize(
    ("method", "path", "raw", "says"), RAW_BODIES, ids=[f"{m} {p} {s}" for m, p, _, s in RAW_BODIES]
)
def test_a_body_that_is_no_json_is_refused_saying_so(
    srv: Served, method: str, path: str, raw: bytes, says: str
) -> None:
    """A body nested deeper than Python's decoder goes, or not JSON at all: a JSON 422 that
    says what is wrong with the body, with or without a login, and nothing changes."""
    from fastapi.testclient import TestClient

    c, h = srv.as_("operator")
    before = _counts(srv)
    with TestClient(srv.app) as anon:
        for client, headers in ((anon, {}), (c, h)):
            r = client.request(
                method, path, content=raw, headers=headers | {"content-type": "application/json"}
            )
            if client is anon and path != "/api/auth/login":
                assert r.status_code in (401, 403, 422), (r.status_code, r.text)
                continue
            assert r.status_code == 422, (r.status_code, r.text[:300])
            assert says in r.json()["detail"], r.text[:300]
    assert _counts(srv) == before
    _still_serving(srv)


def test_an_uploads_file_name_is_kept_as_it_can_be_shown(srv: Served) -> None:
    """A right-to-left override makes ``plan\u202enosj.exe`` read ``planexe.json``; control
    characters, a zero-width space and 1000 characters of name are not a name either. The
    plan is taken, its file name without them, at most 200 characters; nothing else changes."""
    c, h = srv.as_("operator")
    plan = (ROOT / "plans" / "traelen.json").read_bytes()
    for given, kept in (
        ("round 7\u202enosj.plan.json", "round 7nosj.plan.json"),
        ("t\x1b[31m\u200b.json", "t[31m.json"),
        ("\u200b\u2066", "upload"),
        ("x" * 1000 + ".json", "x" * 200),
    ):
        r = c.post("/api/plans", files={"file": (given, plan)}, headers=h)
        assert r.status_code == 201, r.text
        assert r.json()["filename"] == kept, (given, r.json()["filename"])


def test_a_rounds_exclusions_are_taken_up_to_a_plans_largest(srv: Served) -> None:
    """The console sends every excluded id: a plan's 2000 holes, ids of 64 characters, each
    4 bytes in UTF-8, is some 520 kB. That route takes 1 MiB and decodes it on a worker thread
    (the 64 KiB limit of the other routes refused 1000 such ids)."""
    import json

    c, h = srv.as_("operator")
    ids = [f"{i:04d}" + "\U0001d11e" * 60 for i in range(2000)]  # 𝄞: 4 bytes in UTF-8
    holes = [
        {"id": i, "collar": [10, k * 0.003, 2], "toe": [14, k * 0.003, 2]}
        for k, i in enumerate(ids)
    ]
    raw = json.dumps({"frame": "rig", "holes": holes}, ensure_ascii=False).encode()
    plan = c.post("/api/plans", files={"file": ("big.json", raw)}, headers=h)
    assert plan.status_code == 201, plan.text[:300]
    rid = c.post("/api/rounds", json={"plan_id": plan.json()["id"]}, headers=h).json()["id"]
    body = json.dumps({"holes": ids[:1999]}, ensure_ascii=False, separators=(",", ":")).encode()
    assert 450_000 < len(body) < 1024 * 1024
    r = c.put(
        f"/api/rounds/{rid}/excluded",
        content=body,
        headers=h | {"content-type": "application/json"},
    )
    assert r.status_code == 200, r.text[:300]
    assert len(c.get(f"/api/rounds/{rid}").json()["excluded"]) == 1999
    r = c.put(
        f"/api/rounds/{rid}/excluded",
        content=b'{"holes": "1"}',
        headers=h | {"content-type": "application/json"},
    )
    assert r.status_code == 422 and r.json()["detail"].startswith("request refused: holes: ")
    assert len(c.get(f"/api/rounds/{rid}").json()["excluded"]) == 1999  # nothing changed
    over = b'{"holes": [' + b'"1",' * 300_000 + b'"1"]}'  # 1.2 MB: over that route's 1 MiB
    r = c.put(
        f"/api/rounds/{rid}/excluded",
        content=over,
        headers=h | {"content-type": "application/json"},
    )
    assert r.status_code == 413 and "excluded holes' limit" in r.json()["detail"]


def test_a_million_holes_are_refused(srv: Served) -> None:
    c, h = srv.as_("operator")
    before = _counts(srv)
    hole = b'{"id":"%d","collar":[10,0,2],"toe":[14,0,2]},'
    raw = b'{"frame":"rig","holes":[' + b"".join(hole % i for i in range(1_000_000))[:-1] + b"]}"
    assert len(raw) > 16 * 1024 * 1024
    r = c.post("/api/plans", files={"file": ("million.json", raw)}, headers=h)
    assert r.status_code == 413
    few = b'{"frame":"rig","holes":[' + b"".join(hole % i for i in range(100_000))[:-1] + b"]}"
    r = c.post("/api/plans", files={"file": ("many.json", few)}, headers=h)
    assert r.status_code in (413, 422) and "at most" in r.text
    assert _counts(srv) == before
    _still_serving(srv)


def test_login_backs_off_per_user_and_address_and_never_locks_the_user_out(srv: Served) -> None:
    """A guesser at ``adam`` from one address is slowed (429 with ``Retry-After``, growing);
    adam himself, from his own address, logs in at once; so does another user from the
    guesser's address."""
    from fastapi.testclient import TestClient

    from server.throttle import LoginThrottle

    srv.ctx.throttle = LoginThrottle(base_s=30.0)  # first wait 30 s: no race with a slow machine
    with TestClient(srv.app, client=("203.0.113.7", 4000)) as guesser:
        codes = [
            guesser.post(
                "/api/auth/login", json={"username": "adam", "password": f"guess {i}"}
            ).status_code
            for i in range(5)
        ]
        assert codes[:3] == [401] * 3 and codes[3:] == [429, 429]
        r = guesser.post("/api/auth/login", json={"username": "adam", "password": PASSWORD})
        assert r.status_code == 429, "a right guess is refused while backing off"
        assert int(r.headers["retry-after"]) > 0 and "too many failed logins" in r.json()["detail"]
        r = guesser.post("/api/auth/login", json={"username": "vera", "password": PASSWORD})
        assert r.status_code == 200
    with TestClient(srv.app, client=("198.51.100.2", 4000)) as adam:
        r = adam.post("/api/auth/login", json={"username": "adam", "password": PASSWORD})
        assert r.status_code == 200


def _spray(client: Any, n: int = 22) -> list[int]:
    """Made-up names guessed from the client's address: the address's back-off (20 free)."""
    return [
        client.post("/api/auth/login", json={"username": f"nobody{i}", "password": "x"}).status_code
        for i in range(n)
    ]


def test_a_browser_that_logged_in_before_is_not_kept_out_by_a_guesser_at_its_address(
    srv: Served,
) -> None:
    """A guesser spraying made-up names from a shared address (a control room's PC, a NAT)
    puts the address in back-off; a browser without a device cookie is refused there even with
    the right password, but the shared browser where adam and vera logged in before gets both
    in (one cookie per user). A device cookie is its user's alone, is refused forged or as
    another's, and its own guesses back off too."""
    from fastapi.testclient import TestClient

    from server.devicecookie import cookie_name
    from server.throttle import LoginThrottle

    srv.ctx.throttle = LoginThrottle(base_s=30.0)
    shared = ("203.0.113.9", 4000)
    login = "/api/auth/login"
    with TestClient(srv.app, client=shared) as pc, TestClient(srv.app, client=shared) as other:
        for user in ("adam", "vera"):
            r = pc.post(login, json={"username": user, "password": PASSWORD})
            assert r.status_code == 200 and pc.cookies.get(cookie_name(user)), r.headers
        (sent,) = [
            c for c in r.headers.get_list("set-cookie") if c.startswith("jumbo_device_vera=")
        ]
        assert f"path={login}" in sent.lower() and "httponly" in sent.lower(), sent
        device = pc.cookies.get(cookie_name("adam"))
        assert device is not None
        codes = _spray(other)
        assert codes[:20] == [401] * 20 and codes[20:] == [429, 429], codes
        r = other.post(login, json={"username": "adam", "password": PASSWORD})
        assert r.status_code == 429, "no device cookie: throttled by its address"
        for user in ("adam", "vera"):
            r = pc.post(login, json={"username": user, "password": PASSWORD})
            assert r.status_code == 200, (user, r.text)
        for forged in (device[:-2] + "00", device.replace(".", "x", 1), "", "a.b.c.d"):
            other.cookies.set(cookie_name("adam"), forged)
            r = other.post(login, json={"username": "adam", "password": PASSWORD})
            assert r.status_code == 429, forged
        other.cookies.clear()
        other.cookies.set(cookie_name("olga"), pc.cookies.get(cookie_name("adam")))
        r = other.post(login, json={"username": "olga", "password": PASSWORD})
        assert r.status_code == 429, "adam's device cookie says nothing for olga"
        codes = [
            pc.post(login, json={"username": "adam", "password": f"guess {i}"}).status_code
            for i in range(5)
        ]
        assert codes[:3] == [401] * 3 and codes[3:] == [429, 429], codes


def test_a_device_cookie_ends_with_the_password_it_was_earned_with(tmp_path: Path) -> None:
    """A device cookie harvested while someone knew olga's password counts for nothing once
    she has changed it (or an admin reset it, or disabled her): it is bound to the password's
    hash. Her own browser gets a new one with the change."""
    from fastapi.testclient import TestClient

    from server.devicecookie import cookie_name
    from server.throttle import LoginThrottle

    name, login = cookie_name("olga"), "/api/auth/login"
    for s in serve(tmp_path / "d"):
        s.ctx.throttle = LoginThrottle(base_s=30.0)
        at = ("203.0.113.10", 4000)
        with TestClient(s.app, client=at) as olga, TestClient(s.app, client=at) as thief:
            r = olga.post(login, json={"username": "olga", "password": PASSWORD})
            assert r.status_code == 200
            harvested = olga.cookies.get(name)
            new = PASSWORD + " and more"
            r = olga.post(
                "/api/auth/password",
                json={"old_password": PASSWORD, "new_password": new},
                headers={"X-CSRF-Token": r.json()["csrf_token"]},
            )
            assert r.status_code == 200, r.text
            assert olga.cookies.get(name) not in (None, harvested)
            assert _spray(thief)[20:] == [429, 429]
            thief.cookies.set(name, harvested)
            r = thief.post(login, json={"username": "olga", "password": "a guess"})
            assert r.status_code == 429, "the old password's device cookie still counted"
            r = olga.post(login, json={"username": "olga", "password": new})
            assert r.status_code == 200, r.text


def test_a_device_cookie_holds_for_its_user_its_password_and_its_time_only() -> None:
    from server.devicecookie import DEVICE_TTL_S, device_of, issue, password_mark

    mark = password_mark("$argon2id$...one")
    v = issue("s3cret", "Adam", mark, now_s=1_000_000.0)
    assert device_of("s3cret", v, "adam", mark, now_s=1_000_001.0)
    assert device_of("s3cret", v, "ADAM", mark, now_s=1_000_000.0 + DEVICE_TTL_S)
    assert device_of("s3cret", v, "adam", mark, now_s=1_000_001.0 + DEVICE_TTL_S) is None
    assert device_of("s3cret", v, "adam", mark, now_s=999_999.0) is None  # issued in the future
    assert device_of("other", v, "adam", mark, now_s=1_000_001.0) is None
    assert device_of("s3cret", v, "vera", mark, now_s=1_000_001.0) is None
    other = password_mark("$argon2id$...two")
    assert device_of("s3cret", v, "adam", other, now_s=1_000_001.0) is None  # password changed
    assert device_of("s3cret", v, "adam", None, now_s=1_000_001.0) is None  # no user, disabled
    name, nonce, issued, mac = v.split(".")
    assert device_of("s3cret", f"{name}.{nonce}.{int(issued) + 1}.{mac}", "adam", mark) is None
    assert device_of("s3cret", f"{name}.{nonce}.+{issued}.{mac}", "adam", mark) is None


def test_throttle_backoff_doubles_to_its_cap_and_the_window_forgets() -> None:
    from server.throttle import MAX_WAIT_S, LoginThrottle, login_keys

    t = LoginThrottle()
    keys = login_keys("Adam", "10.0.0.1")
    now = 0.0
    waits = []
    for _ in range(12):
        t.failed(keys, now)
        waits.append(t.retry_after_s(keys, now))
    assert waits[:2] == [0.0, 0.0]
    assert waits[2:8] == [1.0, 2.0, 4.0, 8.0, 16.0, 32.0]
    assert waits[8:] == [MAX_WAIT_S] * 4
    assert t.retry_after_s(keys, now + MAX_WAIT_S) == 0.0  # the wait is from the newest failure
    assert t.retry_after_s(login_keys("adam", "10.0.0.2"), now) == 0.0  # another address
    assert t.retry_after_s(keys, now + t.window_s + 1) == 0.0


def test_a_burst_of_parallel_guesses_is_counted_before_any_is_checked() -> None:
    """Logins are checked on 2 threads; the attempts are counted as they arrive, so 50 guesses
    sent at once get 3 checks and 47 refusals, not 50 checks; a success gives its count back."""
    from server.throttle import LoginThrottle, login_keys

    t = LoginThrottle(base_s=30.0)
    keys = login_keys("admin", "10.0.0.9")
    waits = [t.attempt(keys, now=0.0) for _ in range(50)]
    assert waits.count(0.0) == 3 and all(w > 0 for w in waits[3:])
    other = login_keys("vera", "10.0.0.9")
    assert t.attempt(other, now=0.0) == 0.0
    t.succeeded(other)
    assert t.attempt(other, now=0.0) == 0.0  # the address's count got this one back


@pytest.mark.parametrize(
    "route", ["/api/plans", "/api/surveys", "/api/rounds/1/face-scan", "/api/rounds/1/as-drilled"]
)
def test_an_uploads_login_is_checked_before_its_body_is_read(srv: Served, route: str) -> None:
    """A form is parsed on the event loop before the route's login: 999 empty parts held it
    60-70 ms a request, and an e-stop 0.8 s under four such clients with no login. No login, or
    a viewer's: refused before one byte of the body is read (server/uploadgate.py)."""
    from fastapi.testclient import TestClient

    before = _counts(srv)
    size, sent = 20 * 1024 * 1024, 0

    def body() -> Iterator[bytes]:
        nonlocal sent
        part = b'--b\r\ncontent-disposition: form-data; name="f"\r\n\r\n\r\n'
        chunk = part * (64 * 1024 // len(part))
        while sent < size:
            sent += len(chunk)
            yield chunk

    headers = {"content-type": "multipart/form-data; boundary=b"}
    viewer, vh = srv.as_("viewer")
    with TestClient(srv.app) as anon:
        for client, h, code in ((anon, {}, 401), (viewer, vh, 403)):
            sent = 0
            r = client.post(route, content=body(), headers=h | headers)
            assert r.status_code == code, (r.status_code, r.text[:200])
            assert sent <= 128 * 1024, sent  # at most what the transport sent ahead
    c, h = srv.as_("operator")
    plan = (ROOT / "plans" / "traelen.json").read_bytes()
    if route == "/api/plans":  # the operator's upload goes on as before
        r = c.post(route, files={"file": ("t.json", plan)}, headers=h)
        assert r.status_code == 201, r.text[:200]
        before = _counts(srv)
    assert _counts(srv) == before
    _still_serving(srv)


@pytest.mark.parametrize("rid", ["01", "+1", "%201", "1%20", "1_0", "99999999999"])
def test_a_live_socket_takes_a_round_id_as_the_http_routes_do(srv: Served, rid: str) -> None:
    """The HTTP routes refuse ids not written as the server writes them; the round's live
    socket took them (``01`` opened round 1's snapshot)."""
    from starlette.websockets import WebSocketDisconnect

    c, _ = srv.as_("viewer")
    with c.websocket_connect("/api/rounds/1/live") as ws:
        assert ws.receive_json()["round"]["id"] == 1  # written as the server writes it
    with (
        pytest.raises(WebSocketDisconnect) as closed,
        c.websocket_connect(f"/api/rounds/{rid}/live") as ws,
    ):
        ws.receive_json()
    assert closed.value.code == 4404
