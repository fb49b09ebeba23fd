"""The console's trust promises on a real server (uvicorn on loopback, or the ASGI client) and a
real SQLite file: the e-stop answers while uploads and logins flood the server, a session's end
closes its live sockets, every response (500s too) has the security headers, a hostile file name
cannot break or inject the download header, ``/docs`` is off, ``X-Forwarded-For`` is not
believed. The rig link here is a stand-in that records the commands it was given: what is under
test is the server's own scheduling (the real rig's e-stop latency: ``bench/bench_estop.py``)."""

from __future__ import annotations

import contextlib
import json
import re
import statistics
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import unquote

import httpx
import pytest
import uvicorn
from fastapi.testclient import TestClient

from controller.localhost import free_port, wait_port
from controller.wire import Reply
from server.app import uvicorn_options
from server.throttle import LoginThrottle
from tests.conftest import alive
from tests.server_fixtures import PASSWORD, Served, login, serve

ROOT = Path(__file__).resolve().parents[2]


class RecordingHub:
    """Answers every command at once and notes when it came."""

    def __init__(self) -> None:
        self.commands: list[tuple[float, str]] = []

    def command(self, rig_id: str, verb: str, payload: Any = None, timeout_s: float = 5.0) -> Reply:
        self.commands.append((time.monotonic(), verb))
        return Reply(ok=True)

    def state(self, rig_id: str, max_age_s: float = 2.0) -> None:
        return None

    def online(self, rig_id: str) -> bool:
        return True

    def defer(self, job: Any) -> None:
        threading.Thread(target=job).start()  # as RigHub: on another thread, after the answer

    def close(self) -> None:
        pass


@pytest.fixture
def srv(tmp_path: Path) -> Iterator[Served]:
    yield from serve(tmp_path / "data")


@pytest.fixture
def http(srv: Served) -> Iterator[str]:
    """The same app under a real uvicorn on 127.0.0.1 (threads and sockets as in production)."""
    srv.ctx.hub = RecordingHub()
    port = free_port()
    options = uvicorn_options()  # as jumbo up and jumbo serve run it
    server = uvicorn.Server(
        uvicorn.Config(srv.app, host="127.0.0.1", port=port, lifespan="off", **options)
    )
    t = threading.Thread(target=server.run, daemon=True)
    t.start()
    assert wait_port(port, 10)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        t.join(10)


def _logged_in(url: str, user: str = "olga") -> tuple[httpx.Client, dict[str, str]]:
    c = httpx.Client(base_url=url, timeout=60)
    r = c.post("/api/auth/login", json={"username": user, "password": PASSWORD})
    assert r.status_code == 200, r.text
    return c, {"X-CSRF-Token": r.json()["csrf_token"]}


def test_the_estop_answers_while_uploads_and_logins_flood_the_server(
    srv: Served, http: str
) -> None:
    """4 threads uploading 4 MiB plans and 20 threads logging in (argon2, 64 MiB each) without
    pause; meanwhile e-stops: each is commanded and answered within 2 s (before: 30–45 s).

    The flood is 20 right-password logins in flight at once from one address; the real
    throttle counts each in-flight attempt as a failure until it holds, so it would refuse most
    of them with a cheap 429 (as it must against parallel guessing: ``test_hostile.py``) and
    the server would hash little. Here it lets them all through, so argon2 really saturates."""
    srv.ctx.throttle = LoginThrottle(free={"pair": 10_000, "addr": 10_000})
    c, h = _logged_in(http)
    big = (ROOT / "plans" / "traelen.json").read_bytes().replace(b"{", b" " * 64 + b"{")
    big = big + b" " * (4 * 1024 * 1024 - len(big))
    stop = threading.Event()
    done = {"uploads": 0, "logins": 0}

    def upload() -> None:
        uc, uh = _logged_in(http)
        while not stop.is_set():
            r = uc.post("/api/plans", files={"file": ("big.json", big)}, headers=uh)
            assert r.status_code == 201, r.text
            done["uploads"] += 1

    def log_in() -> None:
        with httpx.Client(base_url=http, timeout=120) as lc:
            while not stop.is_set():
                r = lc.post("/api/auth/login", json={"username": "vera", "password": PASSWORD})
                assert r.status_code == 200, r.text
                done["logins"] += 1

    errors: list[BaseException] = []

    def recorded(job: Any) -> Any:
        def run() -> None:
            try:
                job()
            except BaseException as exc:  # a load thread that dies must fail the test
                errors.append(exc)

        return run

    load = [threading.Thread(target=recorded(upload)) for _ in range(4)]
    load += [threading.Thread(target=recorded(log_in)) for _ in range(20)]
    for t in load:
        t.start()
    hub = srv.ctx.hub
    answers, commanded = [], []
    try:
        time.sleep(1.0)  # the flood under way
        for _ in range(10):
            t0 = time.monotonic()
            r = c.post("/api/rigs/r1/estop", headers=h)
            answers.append(time.monotonic() - t0)
            assert r.status_code == 200, r.text
            commanded.append(hub.commands[-1][0] - t0)
            time.sleep(0.2)
    finally:
        stop.set()
        for t in load:
            t.join(120)
    assert not errors, errors
    assert done["uploads"] > 0 and done["logins"] > 0, done
    print(
        f"e-stop under load: answered median {statistics.median(answers) * 1e3:.0f} ms, "
        f"max {max(answers) * 1e3:.0f} ms; commanded max {max(commanded) * 1e3:.0f} ms; {done}"
    )
    # a bound that shows the class of failure gone (it was 30–45 s), with room for a loaded CI
    # machine; the targets (p99 ≤ 100 ms, ESTOP ≤ 150 ms) are measured by bench/bench_estop.py
    assert max(answers) < 2.0, answers
    assert max(commanded) < 2.0, commanded
    from sqlalchemy import func, select

    from server.db import AuditRow

    def recorded() -> int:
        with srv.ctx.db.session() as s:
            return int(s.scalar(select(func.count()).where(AuditRow.action == "estop")) or 0)

    end = time.monotonic() + 30  # written after each answer: every one of them, soon
    while recorded() < 10:
        assert time.monotonic() < end, recorded()
        time.sleep(0.1)
    assert recorded() == 10


def _round_id(srv: Served) -> int:
    c, h = srv.as_("operator")
    r = c.post(
        "/api/plans",
        files={"file": ("t.json", (ROOT / "plans" / "traelen.json").read_bytes())},
        headers=h,
    )
    plan = r.json()
    return int(c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()["id"])


def test_the_live_socket_is_sent_uncompressed(srv: Served, http: str) -> None:
    """A browser offers per-message deflate on the live socket; the server, run as jumbo up and
    jumbo serve run it, takes none: it would compress each frame on the event loop that
    answers the e-stop (a 2000-hole round's snapshot held it tens of ms)."""
    import asyncio

    import websockets

    rid = _round_id(srv)
    c, _ = _logged_in(http, "vera")

    async def extensions() -> tuple[str, str, str | None]:
        async with websockets.connect(
            http.replace("http://", "ws://") + f"/api/rounds/{rid}/live",
            additional_headers={"Cookie": f"jumbo_session={c.cookies['jumbo_session']}"}
            | {"Origin": http},
            compression="deflate",  # (the client's default too, and every browser's)
            max_size=None,
        ) as ws:
            first = json.loads(await ws.recv())["type"]
            assert ws.request is not None and ws.response is not None
            offered = ws.request.headers.get("Sec-WebSocket-Extensions", "")
            return offered, first, ws.response.headers.get("Sec-WebSocket-Extensions")

    offered, first, taken = asyncio.run(extensions())
    assert "permessage-deflate" in offered and first == "snapshot"
    assert taken is None, taken


def test_logout_closes_the_sessions_live_sockets(srv: Served) -> None:
    rid = _round_id(srv)
    with TestClient(srv.app) as c:
        csrf = login(c, "vera", PASSWORD)
        with c.websocket_connect(f"/api/rounds/{rid}/live") as ws:
            assert ws.receive_json()["type"] == "snapshot"
            assert c.post("/api/auth/logout", headers={"X-CSRF-Token": csrf}).status_code == 204
            msg = ws.receive()
            assert msg["type"] == "websocket.close" and msg["code"] == 4401, msg


def test_a_password_change_closes_the_other_sessions_live_sockets(srv: Served) -> None:
    rid = _round_id(srv)
    with TestClient(srv.app) as other, TestClient(srv.app) as me:
        login(other, "olga", PASSWORD)
        csrf = login(me, "olga", PASSWORD)
        with other.websocket_connect(f"/api/rounds/{rid}/live") as ws:
            assert ws.receive_json()["type"] == "snapshot"
            r = me.post(
                "/api/auth/password",
                json={"old_password": PASSWORD, "new_password": "another long one"},
                headers={"X-CSRF-Token": csrf},
            )
            assert r.status_code == 200
            msg = ws.receive()
            assert msg["type"] == "websocket.close" and msg["code"] == 4401, msg
        assert other.get("/api/auth/me").status_code == 401
        assert me.get("/api/auth/me").status_code == 200


def test_every_response_has_the_security_headers_a_500_too(srv: Served) -> None:
    def boom() -> None:
        raise RuntimeError("a bug")

    srv.app.add_api_route("/api/boom", boom)
    with TestClient(srv.app, raise_server_exceptions=False) as c:
        for path, status in (("/api/boom", 500), ("/api/plans", 401), ("/", 200), ("/nope", 404)):
            r = c.get(path)
            assert r.status_code == status, path
            for k in ("content-security-policy", "x-content-type-options", "x-frame-options"):
                assert k in r.headers, (path, k)
        assert c.get("/api/boom").headers["cache-control"] == "no-store"


def test_api_docs_are_off_unless_asked_for(tmp_path: Path) -> None:
    for s in serve(tmp_path / "a"):
        assert s.anon.get("/docs").status_code == 404
        assert s.anon.get("/openapi.json").status_code == 200
    for s in serve(tmp_path / "b", api_docs=True):
        assert s.anon.get("/docs").status_code == 200


@pytest.mark.parametrize(
    "name",
    ['pl"an; filename=evil.exe.json', "flåtten ø.json", "nul\x00byte.json", "crlf\r\nX-A: b.json"]
    + ["\\..\\/etc/passwd.json", "tab\there\ufffd.json", "a" * 300 + ".json", "‮nosj.exe"],
)
def test_a_hostile_file_name_downloads_safely(srv: Served, name: str) -> None:
    """RFC 6266/5987: the header is plain ASCII with one ``filename`` and one ``filename*``;
    the UTF-8 name round-trips without control characters."""
    c, h = srv.as_("operator")
    raw = (ROOT / "plans" / "face-demo.json").read_bytes()
    r = c.post("/api/plans", files={"file": (name, raw)}, headers=h)
    assert r.status_code == 201, r.text
    got = c.get(f"/api/plans/{r.json()['id']}/source")
    assert got.status_code == 200 and got.content == raw
    cd = got.headers["content-disposition"]
    assert cd.isascii() and "\r" not in cd and "\n" not in cd
    m = re.fullmatch(
        r'attachment; filename="([^"\\;]*)"; filename\*=UTF-8\'\'([A-Za-z0-9%._~-]*)', cd
    )
    assert m, cd  # one quoted ASCII fallback, one RFC 5987 value, nothing else
    assert "/" not in m.group(1) and m.group(1).strip()
    utf8 = unquote(m.group(2))
    assert utf8 and all(ch.isprintable() for ch in utf8), utf8


@contextlib.contextmanager
def _jumbo_serve(tmp_path: Path) -> Iterator[int]:
    """A real ``jumbo serve`` (uvicorn, no rigs, no viewer) on a free loopback port."""
    import os
    import subprocess
    import sys

    port = free_port()
    env = os.environ | {
        "JUMBO_DATA_DIR": str(tmp_path),
        "JUMBO_SECRET_KEY": "k" * 40,
        "JUMBO_SECURE_COOKIES": "false",
        "JUMBO_VIEWER": "false",
        "JUMBO_PORT": str(port),
        "JUMBO_RIG_IDS": "[]",
    }
    p = subprocess.Popen(
        [sys.executable, "-m", "jumbo", "serve"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        assert wait_port(port, 30)
        yield port
    finally:
        p.terminate()
        p.wait(15)


def test_x_forwarded_for_is_not_believed_by_default(tmp_path: Path) -> None:
    """``jumbo serve`` (real uvicorn): a guesser changing X-Forwarded-For on every try is still
    one address to the throttle."""
    with _jumbo_serve(tmp_path) as port:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as c:
            codes = [
                c.post(
                    "/api/auth/login",
                    json={"username": "admin", "password": f"guess {i}"},
                    headers={"X-Forwarded-For": f"10.9.{i}.1"},
                ).status_code
                for i in range(5)
            ]
        assert codes[:3] == [401] * 3 and 429 in codes[3:], codes


def test_a_killed_parser_process_does_not_stop_later_uploads(srv: Served) -> None:
    """Uploads are parsed in worker processes (server/offload.py); one killed (out of memory,
    say) breaks the pool, which is made again: the next upload is parsed and stored."""
    from server import offload

    c, h = srv.as_("operator")
    raw = (ROOT / "plans" / "face-demo.json").read_bytes()
    assert c.post("/api/plans", files={"file": ("a.json", raw)}, headers=h).status_code == 201
    pool = offload._pool
    assert pool is not None
    for proc in list(pool._processes.values()):  # type: ignore[attr-defined]
        proc.kill()
        proc.join(10)
    r = c.post("/api/plans", files={"file": ("b.json", raw)}, headers=h)
    assert r.status_code == 201, r.text
    assert offload._pool is not pool


def test_a_parse_that_never_ends_is_refused_and_its_worker_killed() -> None:
    """A decoder stuck on a hostile file (here: a worker that sleeps) is refused after the time
    limit with the project's input error, its worker is killed, and the next parse runs on a
    fresh pool."""
    import time as _time

    from controller.errors import InputError
    from server import offload

    assert offload.run(abs, -3) == 3  # the pool up
    pool = offload._pool
    assert pool is not None
    # every worker the pool has while the parse is stuck (one may be spawned for it), by pid:
    # Process.is_alive() races the pool's own thread reaping the killed worker (os.waitpid
    # in both: the loser sees ECHILD, which multiprocessing reads as "still running")
    pids: set[int] = {p.pid for p in pool._processes.values()}  # type: ignore[attr-defined]
    refused: list[BaseException] = []

    def stuck() -> None:
        try:
            offload.run(_time.sleep, 60, source="stuck.json", timeout_s=1.0)
        except InputError as exc:
            refused.append(exc)

    t0 = _time.monotonic()
    asking = threading.Thread(target=stuck)
    asking.start()
    while asking.is_alive() and offload._pool is pool and _time.monotonic() - t0 < 0.9:
        pids |= {p.pid for p in dict(pool._processes or {}).values()}  # type: ignore[attr-defined]
        _time.sleep(0.01)
    asking.join(15)
    assert _time.monotonic() - t0 < 10
    assert len(refused) == 1, "the stuck parse was not refused"
    assert "stuck.json" in str(refused[0]) and "longer than 1 s" in str(refused[0])
    deadline = _time.monotonic() + 10
    while any(alive(pid) for pid in pids):
        assert _time.monotonic() < deadline, [pid for pid in pids if alive(pid)]
        _time.sleep(0.05)
    assert offload._pool is not pool
    assert offload.run(abs, -4) == 4


def test_a_server_stopping_refuses_the_parses_still_running_or_queued_at_once() -> None:
    """At the server's stop (its lifespan's end: ``offload.close``) a decoder stuck on a hostile
    file, and an upload queued behind it, are refused at once with the input error that says
    so, their workers killed, instead of holding the exit for the parse's 60 s. A parse begun
    after it runs on a fresh pool (a server started again in the same process)."""
    import time as _time

    from controller.errors import InputError
    from server import offload

    assert offload.run(abs, -3) == 3  # the pool up
    pool = offload._pool
    assert pool is not None
    refused: dict[str, BaseException] = {}

    def upload(name: str) -> None:
        try:
            offload.run(_time.sleep, 60, source=name)
        except InputError as exc:
            refused[name] = exc

    askers = [
        threading.Thread(target=upload, args=(f"{k}.json",)) for k in range(offload.WORKERS + 1)
    ]
    for a in askers:
        a.start()
    deadline = _time.monotonic() + 20  # the workers spawned, every parse running or queued
    while sum(1 for p in dict(pool._processes or {}).values()) < offload.WORKERS:  # type: ignore[attr-defined]
        assert _time.monotonic() < deadline
        _time.sleep(0.05)
    _time.sleep(0.5)
    pids = {p.pid for p in dict(pool._processes or {}).values()}  # type: ignore[attr-defined]
    t0 = _time.monotonic()
    offload.close()
    for a in askers:
        a.join(15)
    assert _time.monotonic() - t0 < 5
    assert sorted(refused) == [f"{k}.json" for k in range(offload.WORKERS + 1)]
    for name, exc in refused.items():
        assert name in str(exc) and "the server is stopping" in str(exc), exc
    deadline = _time.monotonic() + 10
    while any(alive(pid) for pid in pids):
        assert _time.monotonic() < deadline, [pid for pid in pids if alive(pid)]
        _time.sleep(0.05)
    assert offload._pool is None
    assert offload.run(abs, -4) == 4


def test_an_upload_queued_behind_a_parse_that_timed_out_is_served_on_the_fresh_pool() -> None:
    """Two parses that never end take both workers; a third upload waits behind them. Their
    timeout replaces the pool, which breaks or cancels what waited in it: the third is sent
    again to the fresh pool and served, not refused."""
    import time as _time

    from controller.errors import InputError
    from server import offload

    assert offload.run(abs, -3) == 3
    results: dict[str, object] = {}

    def upload(name: str, fn: object, arg: object, timeout_s: float | None) -> None:
        try:
            results[name] = offload.run(fn, arg, source=name, timeout_s=timeout_s)  # type: ignore[arg-type]
        except InputError as exc:
            results[name] = exc

    stuck = [
        threading.Thread(target=upload, args=(f"stuck{k}.json", _time.sleep, 60, 2.0))
        for k in range(offload.WORKERS)
    ]
    for a in stuck:
        a.start()
    _time.sleep(0.5)  # both running: the next ones wait
    queued = [
        threading.Thread(target=upload, args=(f"queued{k}.json", abs, -k, None)) for k in range(4)
    ]
    for a in queued:
        a.start()
    for a in [*stuck, *queued]:
        a.join(30)
    for k in range(offload.WORKERS):
        assert "longer than 2 s" in str(results[f"stuck{k}.json"])
    assert [results[f"queued{k}.json"] for k in range(4)] == [0, 1, 2, 3], results


def test_an_upload_cancelled_in_a_pool_replaced_under_it_is_sent_again() -> None:
    """An upload still waiting (not yet handed to a worker) when another parse's timeout
    replaces the pool is cancelled there: it goes to the fresh pool and is served."""
    import time as _time

    from server import offload

    begun = offload._generation
    pool = offload._fresh_pool(begun)
    # the workers busy, and the pool's call queue full behind them (it holds WORKERS + 1)
    busy = [pool.submit(_time.sleep, 3.0) for _ in range(2 * offload.WORKERS + 1)]
    got: list[int] = []
    asking = threading.Thread(target=lambda: got.append(offload.run(abs, -9, source="w.json")))
    asking.start()
    deadline = _time.monotonic() + 20
    while len(pool._pending_work_items) < len(busy) + 1:  # type: ignore[attr-defined]
        assert _time.monotonic() < deadline
        _time.sleep(0.01)
    waiting = [f for f in pool._pending_work_items.values() if f.future not in busy]  # type: ignore[attr-defined]
    assert len(waiting) == 1 and not waiting[0].future.running()
    offload._fresh_pool(
        begun, pool
    )  # as a timeout does: the old pool shut down, its queue cancelled
    asking.join(20)
    assert waiting[0].future.cancelled() and got == [9]
    for f in busy:  # those still queued were cancelled with it; the rest end
        if not f.cancelled():
            f.result(10)


def test_the_workers_stop_when_the_last_server_of_the_process_ends() -> None:
    """Two servers in one process (the tests run several apps): the first one's end leaves the
    other's parse running; the last one's end refuses it."""
    import time as _time

    from controller.errors import InputError
    from server import offload

    refused: list[BaseException] = []

    def upload() -> None:
        try:
            offload.run(_time.sleep, 60, source="long.json")
        except InputError as exc:
            refused.append(exc)

    offload.opened()
    offload.opened()
    asking = threading.Thread(target=upload)
    asking.start()
    _time.sleep(1.0)
    offload.closed()
    asking.join(2.0)
    assert asking.is_alive() and not refused  # still parsing: another server runs
    offload.closed()
    asking.join(10)
    assert not asking.is_alive() and "the server is stopping" in str(refused[0])
    assert offload.run(abs, -2) == 2


def test_a_start_that_failed_leaves_the_next_start_to_connect_the_rigs(tmp_path: Path) -> None:
    """A server whose start failed (here, its Zenoh credentials file missing) counts no
    server: the next start of the same app connects the rigs again, and fails the same way,
    instead of starting with no rigs, as the count left at one made it."""
    from controller.errors import JumboError
    from server.app import bootstrap, create_app
    from server.settings import Settings

    missing = tmp_path / "no-such-credentials"
    ctx, _ = bootstrap(
        Settings(data_dir=tmp_path, dev_mode=True, viewer=False, zenoh_credentials_file=missing)
    )
    app = create_app(ctx, connect_rigs=True)
    for _ in range(2):
        with pytest.raises(JumboError, match="no-such-credentials"), TestClient(app):
            pass
    assert ctx.hub is None


def test_a_header_section_past_its_bound_is_refused_before_the_app(tmp_path: Path) -> None:
    """``jumbo serve`` (real uvicorn): a million small headers, or one Cookie of 8 MiB, held the
    event loop 0.7-0.9 s a request in uvicorn's own callbacks, before any route. Past 100
    headers or 64 KiB of them a request is refused (400) and its connection closed
    (server/httpguard.py); a browser's 20 headers pass."""
    import socket

    def status(port: int, headers: list[tuple[str, str]]) -> str:
        lines = ["GET /api/rounds HTTP/1.1", f"Host: 127.0.0.1:{port}"]
        lines += [f"{k}: {v}" for k, v in headers] + ["Connection: close", "", ""]
        with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
            with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                s.sendall("\r\n".join(lines).encode())  # (refused before all was sent)
            answer = b""
            while chunk := s.recv(65536):
                answer += chunk
        return answer.split(b"\r\n", 1)[0].decode()

    with _jumbo_serve(tmp_path) as port:
        assert " 401 " in status(port, [(f"X-H{i}", "v") for i in range(20)])  # the app: no login
        assert " 400 " in status(port, [(f"X-H{i}", "v") for i in range(101)])
        assert " 400 " in status(port, [("Cookie", "a=b; " * 20_000)])  # 100 kB
        assert " 400 " in status(port, [(f"X-H{i}", "v" * 1000) for i in range(70)])  # 70 kB
