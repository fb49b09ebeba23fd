"""E-stop latency against a real `jumbo up` (server, controller, simulated rig, CAN hub as
processes), idle and under load. One run; prints, asserts nothing.

    .venv/bin/python bench/bench_estop.py [--n 30]

Each e-stop is ``POST /api/rigs/r1/estop`` by a logged-in operator, then a reset (the rig idle
again) and a pause of 0.3 s. Two figures per e-stop:

- API: from sending the request to its answer (the rig confirmed the e-stop).
- rig in ESTOP: from sending the request to the arrival, at a Zenoh subscriber in this process
  connected to the controller, of the controller's ``estop`` event (published in the cycle it
  latched ESTOP and zeroed every valve; the subscriber adds ~1 ms).

Baseline: the same e-stops on the idle system (no other client). Load, from another process
(the operator's client does not share a GIL with 44 load threads): 4 clients uploading 4 MiB
plans without pause, 20 clients logging in with the right password without pause (argon2,
64 MiB each), each from its own loopback address as 20 hosts would (so the throttle lets them
through), and 20 watchers of the live socket. Then 7 clients with no login
(:func:`anonymous_load`). ``--loads viewers``: 4 clients reading a 2000-hole plan and its
round (:func:`viewer_load`); ``--loads sockets``: 4 browsers reconnecting to that round's live
socket (:func:`socket_load`). Targets (issue 11): API p99 ≤ 100 ms, rig in ESTOP ≤ 150 ms.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import multiprocessing
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import websockets
import zenoh

from controller import wire
from controller.link import ZenohConfig
from controller.zenoh_access import read_credentials
from jumbo.launch import launch_up

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_console import PASSWORD, ROOT, first_login


def logged_in(url: str, one_time: str | None = None) -> tuple[httpx.Client, dict[str, str]]:
    if one_time is not None:
        return first_login(url, one_time, timeout_s=120)
    c = httpx.Client(base_url=url, timeout=120)
    r = c.post("/api/auth/login", json={"username": "admin", "password": PASSWORD})
    return c, {"X-CSRF-Token": r.json()["csrf_token"]}


class EventWatcher(threading.Thread):
    """One live socket of the console, in its own thread and loop (load: it receives the
    round's state at 20 Hz)."""

    def __init__(self, url: str, round_id: int, cookie: str) -> None:
        super().__init__(daemon=True)
        self.url, self.round_id, self.cookie = url, round_id, cookie
        self.ready = threading.Event()
        self.stop = False

    def run(self) -> None:
        with contextlib.suppress(websockets.ConnectionClosed, OSError):
            asyncio.run(self._watch())

    async def _watch(self) -> None:
        host = self.url.split("://", 1)[1]
        async with websockets.connect(
            self.url.replace("http://", "ws://") + f"/api/rounds/{self.round_id}/live",
            additional_headers={"Cookie": self.cookie, "Origin": f"http://{host}"},
            max_size=None,
        ) as ws:
            self.ready.set()
            while not self.stop:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(ws.recv(), 0.5)


class RigEstops:
    """The controller's own ``estop`` events, straight from its Zenoh endpoint: when each was
    published (the cycle the controller latched ESTOP and zeroed the valves)."""

    def __init__(self, endpoint: str, identities: Path) -> None:
        self.at: list[float] = []
        # the controller admits the console's identity only (controller/zenoh_access.py)
        creds = read_credentials(identities / "console.cred")
        cfg = ZenohConfig(connect=(endpoint,), user=creds.user, password=creds.password)
        self.session = zenoh.open(cfg.to_zenoh())
        self.sub = self.session.declare_subscriber("jumbo/rig/r1/event", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        if wire.parse(wire.Event, sample.payload.to_bytes()).kind == "estop":
            self.at.append(time.monotonic())

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def one_round(c: httpx.Client, h: dict[str, str]) -> int:
    """A round the e-stops can be heard on (created, not started: the rig stays idle)."""
    plan = c.post(
        "/api/plans",
        files={"file": ("t.json", (ROOT / "plans/traelen.json").read_bytes())},
        headers=h,
    ).json()
    return int(c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()["id"])


def estops(
    c: httpx.Client, h: dict[str, str], watcher: RigEstops, n: int
) -> tuple[list[float], list[float]]:
    api, rig = [], []
    for _ in range(n):
        heard = len(watcher.at)
        t0 = time.monotonic()
        r = c.post("/api/rigs/r1/estop", headers=h)
        api.append(time.monotonic() - t0)
        assert r.status_code == 200, r.text
        end = time.monotonic() + 5
        while len(watcher.at) == heard and time.monotonic() < end:
            time.sleep(0.002)
        rig.append(watcher.at[heard] - t0 if len(watcher.at) > heard else float("nan"))
        c.post("/api/rigs/r1/reset", headers=h).raise_for_status()
        time.sleep(0.3)
    return api, rig


def show(name: str, api: list[float], rig: list[float], base: tuple[float, float]) -> None:
    a, r = np.array(api) * 1e3, np.array(rig) * 1e3
    print(
        f"{name:<28} API p50 {np.median(a):6.1f} ms  p99 {np.percentile(a, 99):6.1f} ms   "
        f"rig in ESTOP p50 {np.nanmedian(r):6.1f} ms  p99 {np.nanpercentile(r, 99):6.1f} ms   "
        f"(p99 × {np.percentile(a, 99) / base[0]:.1f} / × {np.nanpercentile(r, 99) / base[1]:.1f} of idle; "
        f"{int(np.isnan(r).sum())} unheard)"
    )


def load(url: str, rid: int, cookie: str, stop: Any, counts: Any) -> None:
    """The load, in a process of its own (as the attackers' and other users' clients are not
    in the operator's browser): the e-stop client here then measures the server, not this
    process's own GIL queue behind 44 load threads."""
    big = (ROOT / "plans" / "traelen.json").read_bytes()
    big = big + b" " * (4 * 1024 * 1024 - len(big))
    uploaders = [logged_in(url) for _ in range(4)]  # before the login flood throttles them

    def upload(uc: httpx.Client, uh: dict[str, str]) -> None:
        while not stop.is_set():
            uc.post("/api/plans", files={"file": ("big.json", big)}, headers=uh)
            with counts.get_lock():
                counts[0] += 1

    def log_in(address: str) -> None:
        # each from its own loopback address, as 20 hosts: the throttle's per-address keys
        # then let every right password through, so the server really hashes 20 at a time
        transport = httpx.HTTPTransport(local_address=address)
        with httpx.Client(base_url=url, timeout=120, transport=transport) as lc:
            while not stop.is_set():
                r = lc.post("/api/auth/login", json={"username": "admin", "password": PASSWORD})
                with counts.get_lock():
                    counts[{200: 1, 429: 2}.get(r.status_code, 3)] += 1

    watchers = [EventWatcher(url, rid, cookie) for _ in range(20)]
    threads = [threading.Thread(target=upload, args=u, daemon=True) for u in uploaders]
    threads += [
        threading.Thread(target=log_in, args=(f"127.0.0.{10 + i}",), daemon=True) for i in range(20)
    ]
    for t in [*watchers, *threads]:
        t.start()
    stop.wait()
    for w in watchers:
        w.stop = True


def anonymous_load(url: str, stop: Any, counts: Any) -> None:
    """Clients with no login, in a process of their own, each without pause: 2 sending 13 MiB
    of JSON to ``/api/rounds`` and 2 just under 64 KiB (answered 413 and 401: JSON bodies were
    decoded on the event loop before the login was checked), 2 uploading a form of 999 empty
    file parts to ``/api/plans`` (401 before it is read: forms were parsed before the login)
    and 1 sending 200 headers of 300 bytes (400: uvicorn's callbacks, before any route)."""
    huge = b"[" + b"0," * (13 * 512 * 1024) + b"0]"
    small = b"[" + b"0," * (30 * 1024) + b"0]"

    def post(body: bytes) -> None:
        with httpx.Client(base_url=url, timeout=120) as ac:
            while not stop.is_set():
                try:
                    r = ac.post(
                        "/api/rounds", content=body, headers={"content-type": "application/json"}
                    )
                    kind = {413: 0, 401: 1}.get(r.status_code, 3)
                except httpx.TransportError:  # refused on its header, the rest not read
                    kind = 2
                with counts.get_lock():
                    counts[kind] += 1

    parts = (
        b"".join(
            b'--b\r\ncontent-disposition: form-data; name="f%d"; filename="x"\r\n\r\n\r\n' % i
            for i in range(999)
        )
        + b"--b--\r\n"
    )  # 999 empty file parts: a form is parsed before the route's login

    def upload() -> None:
        with httpx.Client(base_url=url, timeout=120) as ac:
            while not stop.is_set():
                try:
                    r = ac.post(
                        "/api/plans",
                        content=parts,
                        headers={"content-type": "multipart/form-data; boundary=b"},
                    )
                    kind = {401: 1}.get(r.status_code, 3)
                except httpx.TransportError:
                    kind = 2
                with counts.get_lock():
                    counts[kind] += 1

    def headers() -> None:  # 200 headers a request: uvicorn's callbacks, before any route
        many = {f"x-h{i}": "v" * 300 for i in range(200)}
        with httpx.Client(base_url=url, timeout=120) as ac:
            while not stop.is_set():
                try:
                    r = ac.get("/api/rounds", headers=many)
                    kind = {400: 0}.get(r.status_code, 3)
                except httpx.TransportError:
                    kind = 2
                with counts.get_lock():
                    counts[kind] += 1

    threads = [threading.Thread(target=post, args=(huge,), daemon=True) for _ in range(2)]
    threads += [threading.Thread(target=post, args=(small,), daemon=True) for _ in range(2)]
    threads += [threading.Thread(target=upload, daemon=True) for _ in range(2)]
    threads += [threading.Thread(target=headers, daemon=True)]
    for t in threads:
        t.start()
    stop.wait()


def biggest_round(c: httpx.Client, h: dict[str, str]) -> tuple[int, int]:
    """A plan of the most holes a plan may have (2000, rig frame, a 50 × 40 grid 0.12 m apart)
    and a round of it: what a viewer's reads cost the most."""
    holes = [
        {"id": f"H{i}-{j}", "collar": [10.7, -3 + i * 0.12, 0.5 + j * 0.12]}
        | {"toe": [15.7, -3 + i * 0.12, 0.5 + j * 0.12]}
        for i in range(50)
        for j in range(40)
    ]
    raw = json.dumps({"name": "2000 holes", "frame": "rig", "holes": holes}).encode()
    plan = c.post("/api/plans", files={"file": ("big.json", raw)}, headers=h)
    plan.raise_for_status()
    rnd = c.post("/api/rounds", json={"plan_id": plan.json()["id"]}, headers=h)
    rnd.raise_for_status()
    return int(plan.json()["id"]), int(rnd.json()["id"])


def viewer_load(url: str, plan_id: int, round_id: int, stop: Any, counts: Any) -> None:
    """4 logged-in clients, in a process of their own, each reading the 2000-hole plan and its
    round without pause (an attack review: a viewer's read of a round that size held the e-stop
    0.6-0.8 s at p99)."""

    clients = [logged_in(url)[0] for _ in range(4)]  # one after another: the throttle's burst

    def read(vc: httpx.Client) -> None:
        while not stop.is_set():
            for path in (f"/api/plans/{plan_id}", f"/api/rounds/{round_id}"):
                r = vc.get(path)
                with counts.get_lock():
                    counts[0 if r.status_code == 200 else 1] += 1

    threads = [threading.Thread(target=read, args=(vc,), daemon=True) for vc in clients]
    for t in threads:
        t.start()
    stop.wait()


def socket_load(url: str, round_id: int, stop: Any, counts: Any) -> None:
    """4 logged-in browsers, in a process of their own, each opening the 2000-hole round's live
    socket, reading its snapshot (some 0.75 MB) and leaving, without pause: a console's page
    reconnecting, or a viewer's tabs (the snapshot's JSON was made on the event loop)."""
    clients = [logged_in(url)[0] for _ in range(4)]  # one after another: the throttle's burst
    host = url.split("://", 1)[1]

    async def reconnect(cookie: str) -> None:
        while not stop.is_set():
            try:
                async with websockets.connect(
                    url.replace("http://", "ws://") + f"/api/rounds/{round_id}/live",
                    additional_headers={"Cookie": cookie, "Origin": f"http://{host}"},
                    max_size=None,
                ) as ws:
                    ok = json.loads(await ws.recv())["type"] == "snapshot"
            except (websockets.ConnectionClosed, OSError):
                ok = False
            with counts.get_lock():
                counts[0 if ok else 1] += 1

    def run(vc: httpx.Client) -> None:
        asyncio.run(reconnect(f"jumbo_session={vc.cookies['jumbo_session']}"))

    threads = [threading.Thread(target=run, args=(vc,), daemon=True) for vc in clients]
    for t in threads:
        t.start()
    stop.wait()


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument(
        "--loads",
        default="logins,anonymous,viewers",
        help="which loads, comma-separated: logins (uploads, logins, watchers), anonymous, "
        "viewers, sockets",
    )
    args = ap.parse_args()
    loads = set(args.loads.split(","))
    data = Path(tempfile.mkdtemp(prefix="bench-estop-")) / "up"
    up = launch_up(data, "--penetration", "0.05", "--no-viewer")
    url, one_time = up.url, up.password
    try:
        c, h = logged_in(url, one_time)
        end = time.monotonic() + 60
        while not (rigs := c.get("/api/rigs").json())[0]["online"] or not rigs[0]["state"]:
            assert time.monotonic() < end, rigs
            time.sleep(0.3)
        rid = one_round(c, h)
        cookie = f"jumbo_session={c.cookies['jumbo_session']}"
        # this jumbo up's own controller (another one on the machine, a CI's say, is not it:
        # a Zenoh session to it, with this data's identity, waited without end)
        ps = subprocess.run(["ps", "-eww", "-o", "ppid=,args="], capture_output=True, text=True)
        mine = [ln for ln in ps.stdout.splitlines() if ln.split()[0] == str(up.proc.pid)]
        m = re.search(
            r"-m controller controller .*--listen (tcp/127\.0\.0\.1:\d+)", "\n".join(mine)
        )
        assert m, "the controller's endpoint"
        watcher = RigEstops(m.group(1), data / "zenoh")
        estops(c, h, watcher, 3)  # warm
        idle = estops(c, h, watcher, args.n)
        a99, r99 = np.percentile(idle[0], 99) * 1e3, np.nanpercentile(idle[1], 99) * 1e3
        show("baseline: idle", *idle, (a99, r99))

        def under(
            target: Any, load_args: tuple[Any, ...], n_counts: int, settle_s: float
        ) -> tuple[tuple[list[float], list[float]], float, list[int], tuple[bool, int | None]]:
            """``target(*load_args, stop, counts)`` in a process of its own, ``settle_s`` to get
            under way, then ``args.n`` e-stops timed under it, then stopped: the e-stop times,
            the seconds they took, the load's counts, and whether it ran all along."""
            stop, counts = ctx.Event(), ctx.Array("i", n_counts)
            loader = ctx.Process(target=target, args=(*load_args, stop, counts), daemon=True)
            loader.start()
            time.sleep(settle_s)
            t0 = time.monotonic()
            loaded = estops(c, h, watcher, args.n)
            took = time.monotonic() - t0
            ran = loader.is_alive()
            stop.set()
            loader.join(30)
            return loaded, took, [int(v) for v in counts[:]], (ran, loader.exitcode)

        ctx = multiprocessing.get_context("spawn")
        big_plan = big_round = 0
        if loads & {"viewers", "sockets"}:
            big_plan, big_round = biggest_round(c, h)
        if "sockets" in loads:
            # counts: snapshots read, sockets that gave none
            loaded, took, counts, _ = under(socket_load, (url, big_round), 2, 3.0)
            show("4 live sockets of 2000 holes", *loaded, (a99, r99))
            print(f"load meanwhile: {counts[0] / took:.1f} snapshots/s of the round")
            if counts[1] or not counts[0]:
                print(f"{counts[1]} sockets gave no snapshot: the load was not what it says")
                return 1
        if "viewers" in loads:
            # counts: reads answered 200, other
            loaded, took, counts, _ = under(viewer_load, (url, big_plan, big_round), 2, 3.0)
            show("4 viewers of 2000 holes", *loaded, (a99, r99))
            print(f"load meanwhile: {counts[0] / took:.1f} reads/s of the plan and its round")
            if counts[1] or not counts[0]:
                print(f"{counts[1]} reads not answered 200: the load was not what it says")
                return 1
        if "logins" not in loads and "anonymous" not in loads:
            return 0
        # counts: uploads; logins answered 200, refused 429, anything else (4 s: its clients
        # logged in, the flood under way)
        loaded, took, counts, (ran, code) = under(load, (url, rid, cookie), 4, 4.0)
        if not ran or min(counts[0], counts[1] + counts[2]) == 0:
            print(f"the load did not run (exit code {code}): no figure under load")
            return 1
        watcher.close()
        show("4 uploads, 20 logins, 20 w.", *loaded, (a99, r99))
        print(
            f"load meanwhile: {counts[0] / took:.1f} uploads/s, logins {counts[1] / took:.1f}/s "
            f"answered and {counts[2] / took:.1f}/s refused by the throttle (429)"
        )
        if counts[3]:
            print(f"{counts[3]} logins got neither 200 nor 429: the load was not what it says")
            return 1

        watcher = RigEstops(m.group(1), data / "zenoh")
        # counts: too large, no login, cut off, other
        loaded, took, counts, _ = under(anonymous_load, (url,), 4, 2.0)
        watcher.close()
        show("7 clients with no login", *loaded, (a99, r99))
        print(
            f"load meanwhile: {(counts[0] + counts[2]) / took:.1f}/s refused as too large (413 "
            f"or 400, or cut off: {counts[2]}), {counts[1] / took:.1f}/s refused for no login (401)"
        )
        if counts[3] or not (counts[0] + counts[2]) or not counts[1]:
            print(f"{counts[3]} answers of another kind: the load was not what it says")
            return 1
    finally:
        try:
            print(f"jumbo up stopped {up.stop():.1f} s after one Ctrl-C")
            errors = up.log.read_text(errors="replace").count("Traceback")
            print(f"tracebacks in its log: {errors} ({up.log})")
        except TimeoutError as exc:
            print(f"{exc}; killed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
