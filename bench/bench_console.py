"""Console benchmark against a real `jumbo up` (server, controller, simulated rig, CAN hub as
processes) while a round drills. One run; prints, asserts nothing.

    .venv/bin/python bench/bench_console.py [--max-watchers 200]

- Telemetry latency controller → browser: WebSocket clients of ``/api/rounds/<id>/live`` (the
  console's own protocol, the ``websockets`` client instead of a browser), receive wall time
  minus the controller's ``sent_unix_s``; p50, p95. Baseline: the same state messages received by
  a Zenoh subscriber in this process, straight from the controller.
- Watchers: N clients at once (1, 10, 25, 50, 100, …); each one's received state rate over 5 s;
  the largest N at which every client still gets 10 Hz or more, with the server's resident memory
  (``VmRSS`` of the `jumbo up` process) at each N.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import re
import subprocess
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import websockets
import zenoh

from controller import wire
from controller.link import ZenohConfig
from controller.zenoh_access import read_credentials
from jumbo.launch import launch_up

ROOT = Path(__file__).resolve().parent.parent
PASSWORD = "bench password 1"


def rss_mb(pid: int) -> float:
    text = Path(f"/proc/{pid}/status").read_text()
    m = re.search(r"VmRSS:\s+(\d+) kB", text)
    return int(m.group(1)) / 1024 if m else float("nan")


def first_login(
    url: str, one_time: str, timeout_s: float = 30
) -> tuple[httpx.Client, dict[str, str]]:
    """The first admin logged in, the one-time password changed to ``PASSWORD``; the client
    and the CSRF header of the new session (the one-time session ended with the change)."""
    c = httpx.Client(base_url=url, timeout=timeout_s)
    csrf = c.post("/api/auth/login", json={"username": "admin", "password": one_time}).json()[
        "csrf_token"
    ]
    r = c.post(
        "/api/auth/password",
        json={"old_password": one_time, "new_password": PASSWORD},
        headers={"X-CSRF-Token": csrf},
    )
    return c, {"X-CSRF-Token": r.json()["csrf_token"]}


def prepare_round(url: str, one_time: str) -> tuple[int, str]:
    c, h = first_login(url, one_time)
    plan = c.post(
        "/api/plans",
        files={"file": ("t.json", (ROOT / "plans/traelen.json").read_bytes())},
        headers=h,
    ).json()
    rnd = c.post("/api/rounds", json={"plan_id": plan["id"]}, headers=h).json()
    end = time.monotonic() + 60
    while not c.get("/api/rigs").json()[0]["online"]:
        assert time.monotonic() < end, "rig offline"
        time.sleep(0.3)
    c.post(f"/api/rounds/{rnd['id']}/check", headers=h).raise_for_status()
    while not c.get(f"/api/rounds/{rnd['id']}").json()["ready"]:
        assert time.monotonic() < end, "checklist"
        time.sleep(0.3)
    c.post(f"/api/rounds/{rnd['id']}/approve", headers=h).raise_for_status()
    c.post(f"/api/rounds/{rnd['id']}/start", headers=h).raise_for_status()
    return rnd["id"], f"jumbo_session={c.cookies['jumbo_session']}"


async def watch(url: str, round_id: int, cookie: str, seconds: float, lat: list[float]) -> int:
    ws_url = url.replace("http://", "ws://") + f"/api/rounds/{round_id}/live"
    host = url.split("://", 1)[1]
    n = 0
    async with websockets.connect(
        ws_url, additional_headers={"Cookie": cookie, "Origin": f"http://{host}"}, max_size=None
    ) as ws:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                raw = await asyncio.wait_for(ws.recv(), left)
            except TimeoutError:
                break
            msg = json.loads(raw)
            if msg["type"] == "state":
                n += 1
                lat.append(time.time() - msg["state"]["sent_unix_s"])
    return n


def zenoh_baseline(endpoint: str, identities: Path, seconds: float) -> list[float]:
    lat: list[float] = []
    creds = read_credentials(identities / "console.cred")  # the only identity admitted
    cfg = ZenohConfig(connect=(endpoint,), user=creds.user, password=creds.password)
    s = zenoh.open(cfg.to_zenoh())

    def on(sample: zenoh.Sample) -> None:
        st = wire.parse(wire.State, sample.payload.to_bytes())
        lat.append(time.time() - st.sent_unix_s)

    sub = s.declare_subscriber("jumbo/rig/r1/state", on)
    time.sleep(seconds)
    sub.undeclare()
    s.close()
    return lat


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-watchers", type=int, default=200)
    args = ap.parse_args()
    data = Path(tempfile.mkdtemp(prefix="bench-console-")) / "up"
    up = launch_up(data, "--penetration", "0.05", "--no-viewer")
    proc, url, pw = up.proc, up.url, up.password
    try:
        round_id, cookie = prepare_round(url, pw)
        # this jumbo up's own controller, not another one on the machine
        ps = subprocess.run(["ps", "-eww", "-o", "ppid=,args="], capture_output=True, text=True)
        ctl = "\n".join(ln for ln in ps.stdout.splitlines() if ln.split()[0] == str(proc.pid))
        m = re.search(r"-m controller controller .*--listen (tcp/127\.0\.0\.1:\d+)", ctl)
        assert m, "controller's endpoint"
        base = zenoh_baseline(m.group(1), data / "zenoh", 5.0)
        one: list[float] = []
        asyncio.run(watch(url, round_id, cookie, 10.0, one))
        b, o = np.array(base), np.array(one)
        print(f"jumbo up at {url}; round {round_id} drilling")
        print(
            f"telemetry latency controller→browser (WebSocket)  p50 {np.median(o) * 1e3:.2f} ms"
            f" p95 {np.percentile(o, 95) * 1e3:.2f} ms ({len(o)} states)"
        )
        print(
            f"  baseline controller→Zenoh subscriber here       p50 {np.median(b) * 1e3:.2f} ms"
            f" p95 {np.percentile(b, 95) * 1e3:.2f} ms; ratio p50 {np.median(o) / np.median(b):.1f}x"
        )
        print(f"server RSS idle watchers 0: {rss_mb(proc.pid):.0f} MB")
        best = 0
        for n in (1, 10, 25, 50, 100, 150, 200, 300, 400):
            if n > args.max_watchers:
                break
            lat: list[float] = []

            async def many(n: int = n, lat: list[float] = lat) -> list[int]:
                return list(
                    await asyncio.gather(
                        *(watch(url, round_id, cookie, 5.0, lat) for _ in range(n))
                    )
                )

            t0 = time.monotonic()
            counts = asyncio.run(many())
            rates = np.array(counts) / 5.0
            mem = rss_mb(proc.pid)
            ok = rates.min() >= 10.0
            print(
                f"watchers {n:4d}: state rate min {rates.min():5.1f} Hz, median {np.median(rates):5.1f} Hz;"
                f" latency p95 {np.percentile(lat, 95) * 1e3:7.1f} ms; server RSS {mem:5.0f} MB"
                f" ({time.monotonic() - t0:.1f} s)"
            )
            if not ok:
                break
            best = n
        print(f"browsers that can watch a round at 10 Hz on this machine: {best} (of those tried)")
    finally:
        up.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
