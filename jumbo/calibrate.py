"""``jumbo calibrate``: the boom driven through designed poses, its targets measured, its model
identified, and a calibrated rig file written.

In process (``--in-process``), the simulated machine stands on the CAN bus, as under ``jumbo
round --in-process``: the controller's control loop drives a :class:`~controller.posedrive.PoseProgram`
through the poses :func:`~controller.calibration.design_poses` chose (clear of the plan's rock by
the controller's face model); at each held pose the simulator's total station measures the
targets on the feed beam with its noise. Over the processes (``--processes``,
:func:`survey_processes`), the controller process drives the same pose program in its own loop
(:mod:`controller.posesession`), and the simulator's process measures with its total station
(:mod:`sim.station`). On a real rig the same measurements come from a file
(``--measurements``: the readings at each pose and the measured targets), and the
identification is the same (:func:`~controller.calibration.identify`).

The measurement file (JSON)::

    {"targets_on_feed_m": [[x, y, z], ...], "sigma_m": 0.001,
     "poses": [{"readings": [6 numbers], "targets_m": [[x, y, z], ...],
                "loaded_targets_m": [[x, y, z], ...]}, ...]}

``loaded_targets_m`` (optional, per pose): the same targets with the feed pressed at its drilling
feed force against a block at its front (the tunnel wall, a timber block); from four such poses
on, the feed's turn under load is identified too (``feed_tilt``), and the controller aims for it.
In process, the simulator presses its feed at each pose.
"""

from __future__ import annotations

import contextlib
import functools
import json
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controller.approval import derive_rig_key, ensure_key, poses_digest, sign, write_rig_key
from controller.calibration import (
    MIN_LOADED_POSES,
    TARGETS_ON_FEED_M,
    Calibration,
    Measurement,
    design_poses,
    identify,
    pressing_poses,
    travel_order,
)
from controller.can.bus import CanConfig, CanPort
from controller.control_loop import ControlLoop
from controller.errors import CalibrationError
from controller.localhost import free_port
from controller.plans import dump_plan
from controller.plans.jsonfmt import RepeatedKeyError, one_of_each
from controller.plans.model import Plan
from controller.posedrive import PoseProgram
from controller.rig_model import RigModel
from controller.sequencer import Feedback, Outputs
from controller.wire import EventKind
from controller.workspace import feed_points, fit_face
from controller.zenoh_access import ensure_install
from jumbo.processes import RigProcesses, supervised_console
from server.link import RigClient
from sim.boom import load_boom
from sim.canio import SimCanNode, open_bus
from sim.face import build_face
from sim.params import load_params
from sim.rig import SimRig
from sim.station import Surveyor
from sim.survey import measure_points

CLEARANCE_M = 1.0
"""Every calibration pose keeps the feed this far from the controller's model of the rock."""


@dataclass
class Survey:
    """What a calibration measured: the target points on the feed, the noise, every pose."""

    targets_on_feed_m: np.ndarray
    sigma_m: float
    poses: list[Measurement]
    left_out: list[str] = field(default_factory=list)
    """Designed poses no move reached clear of the rock, each with why."""

    def to_json(self) -> dict[str, Any]:
        return {
            "targets_on_feed_m": self.targets_on_feed_m.tolist(),
            "sigma_m": self.sigma_m,
            "poses": [
                {"readings": m.readings.tolist(), "targets_m": m.targets_m.tolist()}
                | (
                    {}
                    if m.loaded_targets_m is None
                    else {"loaded_targets_m": m.loaded_targets_m.tolist()}
                )
                for m in self.poses
            ],
        }


def _numbers(
    path: Path, where: str, value: object, shape: tuple[int, ...], what: str
) -> np.ndarray:
    """``value`` as an array of finite numbers of ``shape`` (booleans are not numbers), or
    :class:`CalibrationError` naming the file, ``where`` and what was expected."""

    def flat(v: object) -> list[object]:
        return [x for item in v for x in flat(item)] if isinstance(v, list) else [v]

    try:
        ok = all(isinstance(x, int | float) and not isinstance(x, bool) for x in flat(value))
        arr = np.array(value, dtype=np.float64) if ok else None
    except (ValueError, TypeError):
        arr = None
    if arr is None or arr.shape != shape or not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{path}: {where}: expected {what}")
    return arr


def read_survey(path: Path) -> Survey:
    """A measurement file; :class:`CalibrationError` naming the file and what is wrong."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"), object_pairs_hook=one_of_each)
        raw_pts, raw_sigma, raw_poses = doc["targets_on_feed_m"], doc["sigma_m"], doc["poses"]
    except RepeatedKeyError as exc:
        raise CalibrationError(
            f"{path}: the key {json.dumps(exc.args[0])} is given twice in one object"
        ) from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CalibrationError(f"{path}: not a calibration measurement file ({exc})") from None
    k = len(raw_pts) if isinstance(raw_pts, list) else -1
    pts = _numbers(path, "targets_on_feed_m", raw_pts, (max(k, 1), 3), "[[x, y, z], ...] in metres")
    if isinstance(raw_sigma, bool) or not isinstance(raw_sigma, int | float):
        raise CalibrationError(f"{path}: sigma_m: expected a positive number of metres")
    sigma = float(raw_sigma)
    if not (sigma > 0 and np.isfinite(sigma)):
        raise CalibrationError(f"{path}: sigma_m: expected a positive number of metres")
    if not isinstance(raw_poses, list):
        raise CalibrationError(f"{path}: poses: expected a list of poses")
    poses = []
    points = f"{len(pts)} points [x, y, z]"
    for n, p in enumerate(raw_poses, start=1):
        if not isinstance(p, dict):
            raise CalibrationError(
                f"{path}: pose {n}: expected an object with readings and targets_m"
            )
        readings = _numbers(
            path, f"pose {n}: readings", p.get("readings"), (6,), "6 finite numbers"
        )
        targets = _numbers(path, f"pose {n}: targets_m", p.get("targets_m"), pts.shape, points)
        loaded = p.get("loaded_targets_m")
        if loaded is not None:
            loaded = _numbers(path, f"pose {n}: loaded_targets_m", loaded, pts.shape, points)
        poses.append(Measurement(readings, targets, loaded))
    return Survey(pts, sigma, poses)


def designed_poses(
    rig: RigModel, plan: Plan, n_poses: int, seed: int
) -> tuple[list[np.ndarray], int, list[str]]:
    """The poses of a calibration in travel order: ``n_poses`` designed ones (the feed at least
    :data:`CLEARANCE_M` from the controller's model of the plan's rock), then the feed pressed
    where the round drills (the boom where it stands before each hole, clear of the rock by the
    round's own margin), from the index returned on; and why the pressed ones are left out,
    if they are."""
    model_face = fit_face(plan.collars_m(), plan.toes_m())

    def clear(q: np.ndarray) -> bool:
        return bool(model_face.clearance_m(feed_points(rig, q, 0.0)).min() >= CLEARANCE_M)

    def approachable(q: np.ndarray) -> bool:  # as the round's own moves are checked
        margin = rig.control.workspace_margin_m
        return bool(model_face.clearance_m(feed_points(rig, q, 0.0)).min() >= margin)

    poses = design_poses(rig, n_poses, seed=seed, keep=clear)
    order = travel_order(rig, poses, np.zeros(len(rig.joints)))
    press = [
        q for q in pressing_poses(rig, plan.collars_m(), plan.toes_m(), 0.0) if approachable(q)
    ]
    left_press = []
    if len(press) < MIN_LOADED_POSES:
        left_press = [
            f"the feed pressed: only {len(press)} of the pressing poses are clear of the "
            f"rock, {MIN_LOADED_POSES} needed; the feed's turn under load is not measured"
        ]
        press = []
    order += travel_order(rig, press, order[-1])
    return order, len(order) - len(press), left_press


def survey_in_process(
    rig: RigModel,
    plan: Plan,
    face: str = "smooth",
    seed: int = 1,
    true_rig_seed: int | None = 1,
    n_poses: int = 24,
    sigma_m: float = 0.001,
    progress: Callable[[int, int, float], None] | None = None,
) -> Survey:
    """Drive the simulated machine through the designed poses and measure each;
    ``progress(measured, poses, t_s)`` after each (``t_s`` the simulated time so far)."""
    _drawing(rig)
    params = load_params()
    boom = load_boom(params.deflection, true_rig=params.true_rig, true_rig_seed=true_rig_seed)
    rock = build_face(plan.collars_m(), plan.toes_m(), face, params.face, seed)  # type: ignore[arg-type]
    sim = SimRig(boom, rock, params, seed=seed)
    channel = f"jumbo-cal-{uuid.uuid4().hex[:8]}"
    bus = open_bus("virtual", channel)
    port = CanPort(CanConfig("virtual", channel))
    try:
        node = SimCanNode(sim, bus)
        loop = ControlLoop(rig, port)
        order, first_press, left_press = designed_poses(rig, plan, n_poses, seed)
        program = PoseProgram(rig, order, face=fit_face(plan.collars_m(), plan.toes_m()))
        rng = np.random.default_rng([0x5CA, seed])
        dt = 1.0 / rig.control.rate_hz
        out: list[Measurement] = []
        limit = 120.0 * len(order)
        for k in range(1, round(limit / dt) + 1):
            if program.done:
                break
            t = k * dt
            node.step(dt)
            loop.exchange(t, functools.partial(_tick, program, t))
            if program.ready is not None:
                T = sim.boom.pose(sim.q)
                pts = measure_points(T, TARGETS_ON_FEED_M, sigma_m, rng)
                pts_loaded = None
                if program.index >= first_press:  # then pressed at the drilling feed force
                    front = T[:3, 3] + (sim.boom.slew_to_front_m + sim.q[6]) * T[:3, 0]
                    loaded = sim.boom.loaded_pose(sim.q, front)
                    pts_loaded = measure_points(loaded, TARGETS_ON_FEED_M, sigma_m, rng)
                out.append(Measurement(program.ready, pts, pts_loaded))
                program.next()
                if progress is not None:
                    progress(len(out), len(order), t)
        if program.fault:
            raise CalibrationError(f"the calibration stopped: {program.fault}")
        if not program.done:
            raise CalibrationError(f"the poses were not all reached in {limit:.0f} s")
        left = [f"pose {i + 1}: {why}" for i, why in program.skipped] + left_press
        return Survey(TARGETS_ON_FEED_M.copy(), sigma_m, out, left)
    finally:
        port.close()
        bus.shutdown()


POSE_TIMEOUT_S = 120.0
"""Over the processes, a pose not held this long after the last one stops the calibration."""


@dataclass
class CalibrationRig:
    """The rig-side processes of a calibration over the processes, this process supervising."""

    processes: RigProcesses
    client: RigClient
    surveyor: Surveyor
    rig_key: bytes

    def signed(self, verb: str, session: str, digest: str) -> str:
        """An approval of ``verb`` for ``session``, signed as the server would."""
        return sign(
            self.rig_key, verb, self.client.rig_id, session, "jumbo calibrate", time.time(), digest
        )


@contextlib.contextmanager
def calibration_rig(
    plan: Plan,
    workdir: Path,
    rig_file: Path | None = None,
    face: str = "smooth",
    seed: int = 1,
    true_rig_seed: int | None = 1,
) -> Iterator[CalibrationRig]:
    """The CAN hub, the simulated rig with its total station (``sim/station.py``) and the
    controller (on ``rig_file``, signed commands only, Zenoh identities), each its own process;
    this process logged in as the console, its heartbeat seen. Everything stopped at the end."""
    workdir.mkdir(parents=True, exist_ok=True)
    plan_file = workdir / "plan-rig.json"
    plan_file.write_text(dump_plan(plan, "json"), encoding="utf-8")
    key = ensure_key(workdir / "command.key")
    rig_id = "r1"
    identities = ensure_install(workdir / "zenoh", [rig_id])
    rp = RigProcesses(
        plan_file,
        workdir,
        face=face,
        seed=seed,
        true_rig_seed=true_rig_seed,
        rig_file=rig_file,
        rig_id=rig_id,
        command_key=write_rig_key(key, rig_id, workdir / f"rig-{rig_id}.key"),
        zenoh_identities=identities,
        total_station_port=free_port(),
    )
    client: RigClient | None = None
    surveyor: Surveyor | None = None
    try:
        rp.start_all()
        client = supervised_console(rp, identities, key)
        assert rp.total_station is not None
        surveyor = Surveyor(rp.total_station)
        yield CalibrationRig(rp, client, surveyor, derive_rig_key(key, rig_id))
    finally:
        if surveyor is not None:
            surveyor.close()
        if client is not None:
            client.close()
        rp.stop()


def face_holes(plan: Plan) -> list[dict[str, Any]]:
    """The plan's holes as a ``calibrate`` names the rock its moves keep clear of."""
    return [{"id": h.id, "collar": h.collar, "toe": h.toe} for h in plan.holes]


def survey_processes(
    rig: RigModel,
    plan: Plan,
    workdir: Path,
    rig_file: Path | None = None,
    face: str = "smooth",
    seed: int = 1,
    true_rig_seed: int | None = 1,
    n_poses: int = 24,
    sigma_m: float = 0.001,
    progress: Callable[[int, int, float], None] | None = None,
    poses: list[np.ndarray] | None = None,
) -> Survey:
    """The same survey over the processes (:func:`calibration_rig`): this process sends the
    poses (``cmd/calibrate``), measures each pose the controller says it holds (``pose_held``)
    with the total station and tells it so (``cmd/pose_measured``); the controller drives, and
    stops, the boom. ``poses``: instead of the designed ones (none of them then pressed)."""
    _drawing(rig)
    if poses is None:
        order, first_press, left_press = designed_poses(rig, plan, n_poses, seed)
    else:
        order, first_press, left_press = [np.asarray(q, float) for q in poses], len(poses), []
    session = f"cal-{uuid.uuid4().hex[:12]}"
    with calibration_rig(plan, workdir, rig_file, face, seed, true_rig_seed) as cr:
        client, rp = cr.client, cr.processes
        try:
            wire_poses = [[float(v) for v in q] for q in order]
            holes = face_holes(plan)
            reply = client.command(
                "calibrate",
                {
                    "session_id": session,
                    "poses": wire_poses,
                    "face": holes,
                    "approval": cr.signed("calibrate", session, poses_digest(wire_poses, holes)),
                },
            )
            if not reply.ok:
                raise CalibrationError(f"the controller refused the calibration: {reply.reason}")
            out: list[Measurement] = []
            seen = 0
            last = time.monotonic()
            while True:
                if dead := rp.dead():
                    raise CalibrationError(
                        f"{dead}; the other processes were stopped (logs in {workdir})"
                    )
                if time.monotonic() - last > POSE_TIMEOUT_S:
                    raise CalibrationError(
                        f"no pose held for {POSE_TIMEOUT_S:.0f} s (logs in {workdir})"
                    )
                events = client.events[seen:]
                seen += len(events)
                for ev in events:
                    if ev.data.get("session") != session:
                        continue
                    if ev.kind == EventKind.CALIBRATION_ENDED:
                        if ev.data["status"] != "done":
                            raise CalibrationError(f"the calibration stopped: {ev.data['reason']}")
                        left = [f"pose {s['index'] + 1}: {s['reason']}" for s in ev.data["skipped"]]
                        return Survey(TARGETS_ON_FEED_M.copy(), sigma_m, out, left + left_press)
                    if ev.kind != EventKind.POSE_HELD:
                        continue
                    i = int(ev.data["index"])
                    pts = cr.surveyor.measure(TARGETS_ON_FEED_M, sigma_m, loaded=False)
                    loaded = (
                        cr.surveyor.measure(TARGETS_ON_FEED_M, sigma_m, loaded=True)
                        if i >= first_press
                        else None
                    )
                    out.append(Measurement(np.array(ev.data["readings"]), pts, loaded))
                    reply = client.command(
                        "pose_measured",
                        {
                            "session_id": session,
                            "index": i,
                            "approval": cr.signed("pose_measured", session, str(i)),
                        },
                    )
                    if not reply.ok:
                        raise CalibrationError(
                            f"pose {i + 1}: the controller refused to go on: {reply.reason}"
                        )
                    last = time.monotonic()
                    if progress is not None:
                        progress(len(out), len(order), ev.t_s)
                time.sleep(0.05)
        except KeyboardInterrupt:
            client.command("estop", {"reason": "Ctrl-C"}, timeout_s=1.0)
            raise


def _tick(program: PoseProgram, t_s: float, fb: Feedback) -> Outputs:
    return program.tick(t_s, fb, 0.0)  # the calibration supervises itself: always fresh


def _drawing(rig: RigModel) -> None:
    if rig.calibration is not None:
        raise CalibrationError("calibrate from the rig file's drawing: this one is calibrated")


def calibrate(rig: RigModel, survey: Survey) -> Calibration:
    """Identify the drawing's corrections from the survey (:func:`identify`)."""
    _drawing(rig)
    return identify(rig, survey.poses, survey.targets_on_feed_m, survey.sigma_m)
