"""``jumbo calibrate --processes``: the controller drives the calibration's poses in its own loop
over real CAN and Zenoh, the simulated total station measures the machine as built, and the
controller stops the boom itself on the e-stop, lost supervision and lost CAN feedback. Real
time: about a minute each."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from controller.approval import poses_digest
from controller.calibration import TARGETS_ON_FEED_M
from controller.plans import load_plan
from controller.rig_model import load_rig
from controller.wire import EventKind, Reply
from jumbo.calibrate import (
    CalibrationRig,
    calibration_rig,
    designed_poses,
    face_holes,
    survey_processes,
)
from sim.boom import load_boom
from sim.params import load_params
from tests.conftest import PLANS

pytestmark = pytest.mark.realtime

RIG = load_rig()
PLAN = load_plan(PLANS / "traelen.json")
POSES = designed_poses(RIG, PLAN, 24, 1)[0]


def _wait(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.02)


def test_the_total_station_measures_the_machine_as_built_at_the_poses_the_controller_holds(
    tmp_path: Path,
) -> None:
    survey = survey_processes(RIG, PLAN, tmp_path, true_rig_seed=3, poses=POSES[:3])
    assert len(survey.poses) == 3 and survey.left_out == []
    params = load_params()
    truth = load_boom(params.deflection, true_rig=params.true_rig, true_rig_seed=3)
    err = truth.errors
    for m, commanded in zip(survey.poses, POSES[:3], strict=True):
        assert np.allclose(m.readings, commanded, atol=2e-3)  # held where it was sent
        q = m.readings - err.zero_offsets  # the true joints behind the readings
        q[2] = (m.readings[2] - err.zero_offsets[2]) / err.telescope_scale
        T = truth.pose(np.concatenate([q, [0.0]]))
        expected = TARGETS_ON_FEED_M @ T[:3, :3].T + T[:3, 3]
        # the instrument's 1 mm noise and the encoders' counts: not the drawing's centimetres
        assert np.abs(m.targets_m - expected).max() < 0.006
        drawing = load_boom(params.deflection).pose(np.concatenate([m.readings, [0.0]]))
        assert (
            np.abs(TARGETS_ON_FEED_M @ drawing[:3, :3].T + drawing[:3, 3] - m.targets_m).max()
            > 0.01
        )


def _calibrate(cr: CalibrationRig, session: str) -> Reply:
    poses = [[float(v) for v in q] for q in POSES[:2]]
    holes = face_holes(PLAN)
    return cr.client.command(
        "calibrate",
        {
            "session_id": session,
            "poses": poses,
            "face": holes,
            "approval": cr.signed("calibrate", session, poses_digest(poses, holes)),
        },
    )


def _moving(cr: CalibrationRig) -> bool:
    st = cr.client.state
    return st is not None and st.phase == "CALIBRATING" and any(st.valves[:6])


def _ended(cr: CalibrationRig, session: str) -> dict[str, object] | None:
    for ev in cr.client.events_of(EventKind.CALIBRATION_ENDED):
        if ev.data["session"] == session:
            return ev.data
    return None


def _stopped(cr: CalibrationRig, session: str, timeout_s: float) -> dict[str, object]:
    _wait(lambda: _ended(cr, session) is not None, timeout_s, f"{session} ended")
    _wait(
        lambda: cr.client.state is not None and cr.client.state.phase != "CALIBRATING",
        1.0,
        "a round's phase",
    )
    st = cr.client.state
    assert st is not None and st.valves == (0,) * 8, st
    ended = _ended(cr, session)
    assert ended is not None and ended["status"] == "stopped"
    return ended


def test_the_controller_stops_a_calibration_on_the_e_stop_lost_supervision_and_lost_feedback(
    tmp_path: Path,
) -> None:
    with calibration_rig(PLAN, tmp_path) as cr:
        client = cr.client
        unsigned = client.command(
            "calibrate", {"session_id": "x", "poses": [[0.0] * 6], "face": face_holes(PLAN)}
        )
        assert unsigned.reason == "calibrate refused: no signed approval from the server"

        # the e-stop: valves 0 at once, latched; a calibration refused until reset
        assert _calibrate(cr, "cal-a").ok
        _wait(lambda: _moving(cr), 10, "the boom moving to pose 1")
        from controller.approval import holes_digest

        holes = face_holes(PLAN)[:1]
        start = client.command(
            "start",
            {
                "round_id": "R1",
                "holes": holes,
                "approval": cr.signed("start", "R1", holes_digest(holes)),
            },
        )
        assert start.reason.startswith("calibration cal-a is running")
        assert client.state is not None and client.state.round_id == "cal-a"
        assert client.command("estop", {"reason": "test"}).ok
        ended = _stopped(cr, "cal-a", 1.0)
        assert ended["reason"] == "e-stop: test"
        assert client.state is not None and client.state.phase == "ESTOP"
        assert _calibrate(cr, "cal-b").reason == "the e-stop is latched: reset it first"
        reset = client.command("reset", {"approval": cr.signed("reset", "", "")})
        assert reset.ok, reset.reason

        # a pause, whichever round it names, stops a calibration as well
        _wait(lambda: _calibrate(cr, "cal-p").ok, 10, "a calibration taken once the boom rests")
        _wait(lambda: _moving(cr), 10, "the boom moving")
        assert client.command("pause", {"round_id": "R0"}).ok
        assert _stopped(cr, "cal-p", 1.0)["reason"] == "paused by the supervisor"

        # lost supervision: the supervisor's heartbeat stops
        _wait(lambda: _calibrate(cr, "cal-c").ok, 10, "a calibration taken once the boom rests")
        _wait(lambda: _moving(cr), 10, "the boom moving")
        client.stop_heartbeat()
        ended = _stopped(cr, "cal-c", RIG.safety.supervision_timeout_s + 1.0)
        assert "lost supervision" in str(ended["reason"])
        client.start_heartbeat()

        # lost CAN feedback: the simulated machine killed mid-move
        _wait(lambda: bool(client.state and client.state.supervised), 5, "supervised again")
        _wait(lambda: _calibrate(cr, "cal-d").ok, 10, "a calibration taken once the boom rests")
        _wait(lambda: _moving(cr), 10, "the boom moving")
        cr.processes.kill("sim")
        ended = _stopped(cr, "cal-d", 2.0)
        assert "lost CAN feedback" in str(ended["reason"])
