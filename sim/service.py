"""``jumbo sim``: the simulated rig as its own process on a CAN bus (python-can-remote or any).

It steps the physics every 10 ms of real time (``time_scale`` × faster if asked), builds its rock
face from the plan file's collars (rig frame, read as data), and rewrites the as-drilled survey
file (atomically) whenever a hole is finished, so whoever runs the round can read it at any time.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.commandline import SignalStop, stop_on_signals
from sim.boom import load_boom
from sim.canio import SimCanNode, open_bus
from sim.face import FaceKind, build_face
from sim.faultfile import FaultFileWatch
from sim.params import load_params
from sim.rig import SimRig
from sim.scan import face_scan, write_scan
from sim.survey import as_drilled, dumps, measure_points


@dataclass(frozen=True)
class SimConfig:
    plan: Path
    interface: str = "remote"
    channel: str = "ws://127.0.0.1:54700"
    face: FaceKind = "smooth"
    seed: int = 1
    as_drilled: Path | None = None
    time_scale: float = 1.0
    penetration_m_s: float | None = None
    """Override of ``[rock_drill] penetration_m_s`` (soft rock for demos and browser tests)."""
    faults: Path | None = None
    """The fault file the machine's switches are read from (:mod:`sim.faultfile`)."""
    true_rig_seed: int | None = 1
    """Which machine as built (``sim/truth.py``); ``None``: the rig file's drawing exactly."""
    face_scan: Path | None = None
    """Where the survey scanner's scan of the face is written once, at start (``sim/scan.py``)."""
    total_station: str | None = None
    """The loopback endpoint the simulated total station answers on (``sim/station.py``), for
    ``jumbo calibrate --processes``; ``None``: no instrument."""


def _plan_points(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    doc = json.loads(path.read_text(encoding="utf-8"))
    if doc.get("frame", "rig") != "rig":
        raise SystemExit(f"{path}: the simulator needs the plan in the rig frame")
    holes = doc["holes"]
    return (
        [str(h["id"]) for h in holes],
        np.array([h["collar"] for h in holes], float),
        np.array([h["toe"] for h in holes], float),
    )


def run(
    cfg: SimConfig,
    stop: threading.Event | SignalStop,
    on_loop_start: Callable[[], None] | None = None,
) -> None:
    params = load_params()
    if cfg.penetration_m_s is not None:
        params = params.in_rock(cfg.penetration_m_s)
    ids, collars, toes = _plan_points(cfg.plan)
    rock = build_face(collars, toes, cfg.face, params.face, cfg.seed)
    rig = SimRig(
        load_boom(params.deflection, true_rig=params.true_rig, true_rig_seed=cfg.true_rig_seed),
        rock,
        params,
        seed=cfg.seed,
    )
    if cfg.face_scan is not None:  # whole or not at all: whoever waits for it reads it once
        sv = params.survey
        points = face_scan(rock, sv.scan_spacing_m, sv.scan_noise_sigma_m, cfg.seed)
        part = write_scan(cfg.face_scan.with_name(cfg.face_scan.name + ".part.ply"), points)
        os.replace(part, cfg.face_scan)
    bus = open_bus(cfg.interface, cfg.channel)
    node = SimCanNode(rig, bus)
    step_lock = threading.Lock()
    station = None
    if cfg.total_station is not None:
        from sim.station import TotalStation

        rng = np.random.default_rng([0x5CA, cfg.seed])

        def measure(points_fs: np.ndarray, sigma_m: float, loaded: bool) -> np.ndarray:
            """Where the targets are: the true boom, pressed at its feed force if ``loaded``."""
            T = rig.boom.pose(rig.q)
            if loaded:
                front = T[:3, 3] + (rig.boom.slew_to_front_m + rig.q[6]) * T[:3, 0]
                T = rig.boom.loaded_pose(rig.q, front)
            return measure_points(T, points_fs, sigma_m, rng)

        station = TotalStation(cfg.total_station, measure, step_lock)
        print(f"jumbo sim: total station on {cfg.total_station}", file=sys.stderr, flush=True)
    period = params.dt_s / cfg.time_scale
    watch = FaultFileWatch(cfg.faults) if cfg.faults is not None else None
    if on_loop_start is not None:
        on_loop_start()  # start-up done: ``jumbo sim`` turns this thread real-time here
    t0 = time.monotonic()
    written = 0
    k = 0
    try:
        while not stop.is_set():
            k += 1
            if watch is not None:
                try:
                    if (faults := watch.poll()) is not None:
                        rig.faults = faults
                        print(f"jumbo sim: faults now {faults}", file=sys.stderr, flush=True)
                except ValueError as exc:
                    print(f"jumbo sim: {exc}; the switches stay as they were", file=sys.stderr)
            with step_lock:
                node.step(params.dt_s)
            if cfg.as_drilled is not None and len(rig.drilled) != written:
                written = len(rig.drilled)
                tmp = cfg.as_drilled.with_suffix(".tmp")
                tmp.write_text(
                    dumps(
                        as_drilled(rig.drilled, ids, collars, params.survey.noise_sigma_m, cfg.seed)
                    ),
                    encoding="utf-8",
                )
                os.replace(tmp, cfg.as_drilled)
            delay = t0 + k * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    finally:
        if station is not None:
            station.close()
        # python-can-remote's shutdown waits forever for a hub that is gone: bound it.
        closer = threading.Thread(target=bus.shutdown, name="can-shutdown", daemon=True)
        closer.start()
        closer.join(1.0)


def main(cfg: SimConfig, on_loop_start: Callable[[], None] | None = None) -> int:
    stop = stop_on_signals()
    run(cfg, stop, on_loop_start)
    return 0
