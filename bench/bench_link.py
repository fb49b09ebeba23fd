"""Zenoh link benchmark with the hub, the simulated rig and the controller as separate processes,
while the controller drills a short round. One run; prints, asserts nothing.

    .venv/bin/python bench/bench_link.py [--seconds 15]

- Telemetry latency, controller → subscriber: receive wall time minus the ``sent_unix_s`` the
  controller stamped on each state message (same machine, same clock). Baseline: the same
  message published by one Zenoh session and received by another over TCP loopback, in this
  process.
- Command round trip: ``pause`` of a round that does not exist (answered by the control loop,
  so up to one 10 ms cycle of queueing is part of it). Baseline: a queryable in this process
  that answers at once.
- Control-loop jitter: the controller's own cycle period p50 and p99 over its last 5 s (reported
  in its state), against a baseline: the same sleep-paced 100 Hz loop doing nothing, run in this
  process during the same window.
"""

from __future__ import annotations

import argparse
import random
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from controller import wire
from controller.link import ZenohConfig
from controller.localhost import free_port
from controller.plans import Plan, dump_plan, load_plan
from jumbo.processes import RigProcesses
from server.link import RigClient


def short_plan() -> Plan:
    """The first two Flekkefjord holes: long enough to keep the controller busy."""
    plan = load_plan(Path(__file__).resolve().parent.parent / "plans" / "flekkefjord.json")
    return plan.model_copy(update={"holes": plan.holes[:2]})


def sleep_paced_periods(seconds: float, dt: float) -> np.ndarray:
    """The controller's pacing (sleep to the next deadline, no spin), doing no work."""
    n = round(seconds / dt)
    starts = np.empty(n)
    t0 = time.monotonic()
    for k in range(n):
        starts[k] = time.monotonic()
        delay = t0 + (k + 1) * dt - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return np.diff(starts)


def raw_zenoh_baseline(sample_state: bytes, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Latency of a publish and round trip of a query between two sessions on TCP loopback."""
    port = free_port()
    a = zenoh.open(ZenohConfig(listen=(f"tcp/127.0.0.1:{port}",)).to_zenoh())
    b = zenoh.open(ZenohConfig(connect=(f"tcp/127.0.0.1:{port}",)).to_zenoh())
    lat: list[float] = []
    got = threading.Event()

    def on_sample(s: zenoh.Sample) -> None:
        sent = float(s.attachment.to_bytes().decode()) if s.attachment else 0.0
        lat.append(time.time() - sent)
        got.set()

    sub = b.declare_subscriber("bench/state", on_sample)
    qbl = a.declare_queryable("bench/cmd", lambda q: q.reply(q.key_expr, b'{"ok":true}'))
    pub = a.declare_publisher("bench/state")
    time.sleep(1.0)
    for _ in range(n):
        got.clear()
        pub.put(sample_state, attachment=repr(time.time()).encode())
        got.wait(1.0)
        time.sleep(0.05)
    rtt = []
    for _ in range(n):
        t0 = time.perf_counter()
        list(b.get("bench/cmd", timeout=2.0))
        rtt.append(time.perf_counter() - t0)
    sub.undeclare()
    qbl.undeclare()
    a.close()
    b.close()
    return np.array(lat), np.array(rtt)


def ms(x: np.ndarray, q: float) -> float:
    return float(np.percentile(x, q) * 1e3)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=15.0)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-link-"))
    plan = short_plan()
    (work / "plan.json").write_text(dump_plan(plan, "json"))
    rp = RigProcesses(work / "plan.json", work, insecure=True)  # the link alone, unsigned
    rp.start_all()
    client = RigClient("r1", ZenohConfig(connect=(rp.zenoh_endpoint,)))
    latencies: list[float] = []
    cycle: list[tuple[float, float]] = []
    last_state = b""

    def on_state(sample: zenoh.Sample) -> None:
        nonlocal last_state
        now = time.time()
        last_state = sample.payload.to_bytes()
        st = wire.parse(wire.State, last_state)
        latencies.append(now - st.sent_unix_s)
        if st.cycle_p99_ms:
            cycle.append((st.cycle_p50_ms, st.cycle_p99_ms))

    try:
        assert client.wait_online(30), "controller offline"
        client.start_heartbeat()
        end = time.monotonic() + 30
        while not (client.state and client.state.machine_ok):
            assert time.monotonic() < end and not rp.dead(), rp.dead() or "no CAN feedback"
            time.sleep(0.1)
        holes = [{"id": h.id, "collar": h.collar, "toe": h.toe} for h in plan.holes]
        assert client.command("start", {"round_id": "bench", "holes": holes}).ok
        sub = client.hub.session.declare_subscriber("jumbo/rig/r1/state", on_state)
        base_periods: list[np.ndarray] = []
        pacer = threading.Thread(
            target=lambda: base_periods.append(sleep_paced_periods(args.seconds, 0.01))
        )
        pacer.start()
        rtt = []
        t_end = time.monotonic() + args.seconds
        while time.monotonic() < t_end:
            t0 = time.perf_counter()
            reply = client.command("pause", {"round_id": "no-such-round"})
            rtt.append(time.perf_counter() - t0)
            assert not reply.ok
            time.sleep(0.1 + random.uniform(0.0, 0.01))  # not phase-locked to the 10 ms cycle
        pacer.join()
        sub.undeclare()
        phase = client.state.phase if client.state else "?"
        assert rp.dead() is None, rp.dead()
    finally:
        client.close()
        rp.stop()
    lat = np.array(latencies)
    rtt_a = np.array(rtt)
    base_lat, base_rtt = raw_zenoh_baseline(last_state, 200)
    print(f"processes: hub, simulated rig, controller; round phase at the end: {phase}")
    print(
        f"telemetry latency  controller→subscriber p50 {ms(lat, 50):.2f} ms p99 {ms(lat, 99):.2f} ms"
        f" ({len(lat)} states, {len(lat) / args.seconds:.1f} Hz)"
    )
    print(
        f"  baseline         raw zenoh pub→sub      p50 {ms(base_lat, 50):.2f} ms p99 {ms(base_lat, 99):.2f} ms"
        f"  ratio p50 {np.median(lat) / np.median(base_lat):.1f}x"
    )
    print(
        f"command round trip pause (control loop)  p50 {ms(rtt_a, 50):.2f} ms p99 {ms(rtt_a, 99):.2f} ms"
        f" ({len(rtt_a)} queries)"
    )
    print(
        f"  baseline         raw zenoh get→reply    p50 {ms(base_rtt, 50):.2f} ms p99 {ms(base_rtt, 99):.2f} ms"
        f"  ratio p50 {np.median(rtt_a) / np.median(base_rtt):.1f}x"
    )
    c = np.array(cycle[-1]) if cycle else np.array([np.nan, np.nan])
    b = base_periods[0] * 1e3
    print(
        f"control cycle      controller process     p50 {c[0]:.2f} ms p99 {c[1]:.2f} ms (last 5 s)"
    )
    print(
        f"  baseline         idle sleep-paced loop  p50 {np.median(b):.2f} ms p99 {np.percentile(b, 99):.2f} ms"
        f"  ratio p99 {c[1] / np.percentile(b, 99):.2f}x"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
