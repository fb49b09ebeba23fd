"""Calibration against the simulated machine as built: the poses are reached through the
controller's own loop over CAN, the identified encoder zeros fall within 3σ of the simulator's
truth, the calibrated rig file loads and aims the boom better; bad data is refused with its
reason."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.calibration import (
    TARGETS_ON_FEED_M,
    Measurement,
    calibrated_rig_text,
    design_poses,
    identify,
)
from controller.errors import CalibrationError
from controller.plans import load_plan
from controller.rig_model import DEFAULT_RIG_PATH, load_rig, parse_rig
from jumbo.calibrate import read_survey, survey_in_process
from sim.boom import load_boom
from sim.params import load_params
from tests.conftest import PLANS, shortened, soft_rock

RIG = load_rig()
P = load_params()


PROGRESS: list[tuple[int, int, float]] = []
"""What the in-process survey said after each pose (``jumbo calibrate`` prints it)."""


@pytest.fixture(scope="module")
def surveyed() -> tuple[object, object]:
    plan = load_plan(PLANS / "traelen.json")
    survey = survey_in_process(
        RIG,
        plan,
        "smooth",
        seed=1,
        true_rig_seed=3,
        n_poses=22,
        progress=lambda k, n, t: PROGRESS.append((k, n, t)),
    )
    return survey, identify(RIG, survey.poses, survey.targets_on_feed_m, survey.sigma_m)


def test_the_survey_says_how_far_it_is_after_each_pose(surveyed) -> None:  # type: ignore[no-untyped-def]
    survey, _ = surveyed
    # of the poses it drove to: those measured, and those no move reached (left out)
    driven = len(survey.poses) + sum(w.startswith("pose ") for w in survey.left_out)
    assert [k for k, _, _ in PROGRESS] == list(range(1, len(survey.poses) + 1))
    assert {m for _, m, _ in PROGRESS} == {driven}
    times = [t for _, _, t in PROGRESS]
    assert times == sorted(times) and times[0] > 0


def test_the_identified_zeros_are_the_machines_within_three_sigma(surveyed) -> None:  # type: ignore[no-untyped-def]
    survey, cal = surveyed
    truth = load_boom(P.deflection, true_rig=P.true_rig, true_rig_seed=3).errors
    loaded = [m for m in survey.poses if m.loaded_targets_m is not None]
    assert len(survey.poses) == 22 + len(loaded) and len(loaded) >= 9 and cal.condition < 1e4
    assert cal.residual_rms_m < 2 * np.sqrt(3) * survey.sigma_m  # the model fits to the noise
    for i, j in enumerate(RIG.joints):
        est, sd = cal.value(f"{j.name}.zero"), cal.std(f"{j.name}.zero")
        assert abs(est - truth.zero_offsets[i]) <= 3 * sd, (j.name, est, sd, truth.zero_offsets[i])
        assert sd < 0.002  # determined better than the spread it came from
    scale = cal.value("boom_telescope.scale")
    assert abs(scale - (truth.telescope_scale - 1)) <= 3 * cal.std("boom_telescope.scale")


def test_the_calibrated_rig_file_loads_and_reads_the_encoders_through_its_zeros(surveyed) -> None:  # type: ignore[no-untyped-def]
    survey, cal = surveyed
    text = calibrated_rig_text(DEFAULT_RIG_PATH.read_text(encoding="utf-8"), RIG, cal, "test")
    rig = parse_rig(text)
    assert rig.calibration is not None and rig.calibration.poses == len(survey.poses)
    assert "boom_slew.zero" in rig.calibration.sigma and "feed_tilt.a_p" in rig.calibration.sigma
    assert cal.feed_tilt is not None
    assert np.allclose(rig.calibration.feed_tilt, cal.feed_tilt.values, rtol=1e-8)
    r = np.array([0.1, 0.2, 1.0, 0.0, -0.1, 0.05])
    q = rig.joints_from_readings(r)
    assert np.allclose(q * np.array(rig.calibration.scale) + np.array(rig.calibration.zero), r)
    # commanding what droops into a pose: loaded(unloaded(q)) is q
    assert np.allclose(rig.loaded(rig.unloaded(q)), q, atol=1e-9)
    assert parse_rig(calibrated_rig_text(text, rig, cal, "again")).calibration is not None


def _hole_turns(rig, boom) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """At every Trælen hole's pose (the calibrated rig's aim): the machine's own turn of the
    feed under the feed force, and the calibrated model's (rotation vectors across the feed)."""
    from controller.reach import check_holes

    plan = load_plan(PLANS / "traelen.json")
    reach = check_holes(rig, [h.id for h in plan.holes], plan.collars_m(), plan.toes_m())
    true, model = [], []
    for r in reach:
        q = np.array((*r.joints, r.feeder_telescope_m))
        T = boom.pose(q)
        front = T[:3, 3] + (boom.slew_to_front_m + q[6]) * T[:3, 0]
        L = boom.loaded_pose(q, front)
        true.append(np.cross(T[:3, 0], L[:3, 0]))
        xm = rig.pose(np.array(r.joints))[:3, 0]
        model.append(np.cross(xm, rig.drilling_axis(xm, front)))
    return np.array(true), np.array(model)


def test_the_feeds_turn_under_load_is_identified_where_the_round_drills(surveyed) -> None:  # type: ignore[no-untyped-def]
    """Pressed at the drilling feed force at poses like the round's, the feed's turn is
    identified: at the Trælen holes the model's turn is the machine's within 2 mrad, against
    3-6 mrad of turn, and the rest is at most a third of it."""
    _, cal = surveyed
    rig = parse_rig(
        calibrated_rig_text(DEFAULT_RIG_PATH.read_text(encoding="utf-8"), RIG, cal, "test")
    )
    boom = load_boom(P.deflection, true_rig=P.true_rig, true_rig_seed=3)
    true, model = _hole_turns(rig, boom)
    size = np.linalg.norm(true, axis=1)
    left = np.linalg.norm(true - model, axis=1)
    assert size.min() > 0.002, size
    assert left.max() < 0.002 and left.mean() < size.mean() / 3, (left, size)
    assert cal.feed_tilt is not None and cal.feed_tilt.residual_rms_rad < 0.002


def test_too_few_or_alike_loaded_poses_are_refused() -> None:
    """Three poses measured loaded, twelve at one pose, eight at one height, or two targets:
    the turn's terms are not told apart, each refused with the reason."""
    from controller.calibration import geometry, identify_feed_tilt, parameter_names

    boom = load_boom(P.deflection, true_rig=P.true_rig, true_rig_seed=1)
    q = np.array([0.1, -0.1, 1.0, 0.0, 0.1, 0.0, 0.0])
    T = boom.pose(q)
    front = T[:3, 3] + boom.slew_to_front_m * T[:3, 0]
    L = boom.loaded_pose(q, front)
    pts = TARGETS_ON_FEED_M @ T[:3, :3].T + T[:3, 3]
    pts_l = TARGETS_ON_FEED_M @ L[:3, :3].T + L[:3, 3]
    same = [Measurement(boom.readings(q[:6]), pts, pts_l) for _ in range(12)]
    g = geometry(RIG, np.zeros(len(parameter_names(RIG))))
    with pytest.raises(CalibrationError, match="needs at least 4"):
        identify_feed_tilt(RIG, g, same[:3], 0.001, TARGETS_ON_FEED_M)
    with pytest.raises(CalibrationError, match="do not tell the feed's turn under load apart"):
        identify_feed_tilt(RIG, g, same, 0.001, TARGETS_ON_FEED_M)
    # only the slew varied: the front at one height, a_p and b_p not told apart
    slewed = []
    for th1 in np.linspace(-0.4, 0.4, 8):
        qs = q.copy()
        qs[0] = th1
        Ts = boom.pose(qs)
        Ls = boom.loaded_pose(qs, Ts[:3, 3] + boom.slew_to_front_m * Ts[:3, 0])
        slewed.append(
            Measurement(
                boom.readings(qs[:6]),
                TARGETS_ON_FEED_M @ Ts[:3, :3].T + Ts[:3, 3],
                TARGETS_ON_FEED_M @ Ls[:3, :3].T + Ls[:3, 3],
            )
        )
    with pytest.raises(CalibrationError, match="do not tell the feed's turn under load apart"):
        identify_feed_tilt(RIG, g, slewed, 0.001, TARGETS_ON_FEED_M)
    # two targets fix no roll about the line between them
    two = [Measurement(m.readings, m.targets_m[:2], m.loaded_targets_m[:2]) for m in slewed]  # type: ignore[index]
    with pytest.raises(CalibrationError, match="at least three targets"):
        identify_feed_tilt(RIG, g, two, 0.001, TARGETS_ON_FEED_M[:2])
    assert (
        identify_feed_tilt(
            RIG, g, [Measurement(m.readings, m.targets_m) for m in same], 0.001, TARGETS_ON_FEED_M
        )
        is None
    )


def test_poses_that_cannot_tell_the_parameters_apart_are_refused() -> None:
    """Twenty-two times the same pose: as many equations, and nothing told apart."""
    boom = load_boom(P.deflection, true_rig=P.true_rig, true_rig_seed=1)
    q = np.array([0.1, -0.1, 1.0, 0.0, 0.1, 0.0])
    T = boom.pose(q)
    pts = TARGETS_ON_FEED_M @ T[:3, :3].T + T[:3, 3]
    same = [Measurement(boom.readings(q), pts) for _ in range(22)]
    with pytest.raises(CalibrationError, match="the poses do not determine the parameters"):
        identify(RIG, same, TARGETS_ON_FEED_M, 0.001)
    with pytest.raises(CalibrationError, match="equations for 33 parameters"):
        identify(RIG, same[:2], TARGETS_ON_FEED_M, 0.001)
    with pytest.raises(CalibrationError, match="at least two targets"):
        identify(RIG, same, TARGETS_ON_FEED_M[:1], 0.001)


def test_the_designed_poses_keep_what_they_are_told_to(tmp_path: Path) -> None:
    poses = design_poses(RIG, 20, candidates=60, keep=lambda q: q[2] < 1.0)
    assert len(poses) == 20 and all(q[2] < 1.0 for q in poses)
    assert all(np.all(q >= RIG.q_min) and np.all(q <= RIG.q_max) for q in poses)
    with pytest.raises(CalibrationError, match="clear of the rock"):
        design_poses(RIG, 20, candidates=30, keep=lambda q: False)


@pytest.mark.parametrize(
    "doc, says",
    [
        ("not json", "not a calibration measurement file"),
        ({"sigma_m": 0.001, "poses": []}, "not a calibration measurement file"),
        ({"targets_on_feed_m": [[0, 0]], "sigma_m": 0.001, "poses": []}, "targets_on_feed_m"),
        ({"targets_on_feed_m": [[0, 0, 0]], "sigma_m": -1, "poses": []}, "sigma_m"),
        (
            {
                "targets_on_feed_m": [[0, 0, 0]],
                "sigma_m": 0.001,
                "poses": [{"readings": [0] * 5, "targets_m": [[0, 0, 0]]}],
            },
            "pose 1: readings",
        ),
        (
            {
                "targets_on_feed_m": [[0, 0, 0]],
                "sigma_m": 0.001,
                "poses": [{"readings": [0] * 6, "targets_m": [[0, 0, "x"]]}],
            },
            "pose 1: targets_m",
        ),
        (
            {
                "targets_on_feed_m": [[0, 0, 0]],
                "sigma_m": 0.001,
                "poses": [{"readings": [0] * 6, "targets_m": [[0, 0, 0], [1, 1, 1]]}],
            },
            "pose 1: targets_m",
        ),
        (
            {
                "targets_on_feed_m": [[0, 0, 0]],
                "sigma_m": 0.001,
                "poses": [
                    {
                        "readings": [0] * 6,
                        "targets_m": [[0, 0, 0]],
                        "loaded_targets_m": [[0, 0, 0], [1, 1, 1]],
                    }
                ],
            },
            "pose 1: loaded_targets_m",
        ),
        (
            {"targets_on_feed_m": [[0, 0, 0]], "sigma_m": 0.001, "poses": [[0] * 6]},
            "pose 1: expected an object",
        ),
        (
            {
                "targets_on_feed_m": [[0, 0, 0]],
                "sigma_m": 0.001,
                "poses": [{"readings": [0] * 6, "targets_m": [[0, 0, True]]}],
            },
            "pose 1: targets_m",
        ),
        (
            {
                "targets_on_feed_m": [[0, 0, 0]],
                "sigma_m": 0.001,
                "poses": [
                    {"readings": [0] * 6, "targets_m": [[0, 0, 0]], "loaded_targets_m": [[0, 0]]}
                ],
            },
            "pose 1: loaded_targets_m",
        ),
        (  # two readings of the total station's noise: which was meant?
            '{"targets_on_feed_m": [[0, 0, 0]], "sigma_m": 0.001, "sigma_m": 0.01, "poses": []}',
            'the key "sigma_m" is given twice in one object',
        ),
    ],
)
def test_a_bad_measurement_file_names_the_file_and_the_field(
    tmp_path: Path, doc: object, says: str
) -> None:
    path = tmp_path / "m.json"
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc), encoding="utf-8")
    with pytest.raises(CalibrationError, match=says) as e:
        read_survey(path)
    assert str(path) in str(e.value)


def test_the_calibrated_rig_drills_the_round_at_least_twice_as_well(surveyed) -> None:  # type: ignore[no-untyped-def]
    """The Trælen round on a smooth face, on the same machine as built and seed: the rig file's
    drawing (the paper-faithful baseline) against the calibrated rig file, and the calibrated
    rig file without its feed's turn under load. Its holes are drilled 1 m deep, not 5, in a soft
    rock (:func:`soft_rock`): the collar and the direction are set at the collar and by the
    feed's pose under load."""
    from controller.plans.asdrilled import validate_as_drilled
    from controller.report import build_report
    from jumbo.localround import LocalRound

    _, cal = surveyed
    calibrated = parse_rig(
        calibrated_rig_text(DEFAULT_RIG_PATH.read_text(encoding="utf-8"), RIG, cal, "test")
    )
    assert calibrated.calibration is not None
    unturned = calibrated.model_copy(
        update={"calibration": calibrated.calibration.model_copy(update={"feed_tilt": (0.0,) * 4})}
    )
    plan = shortened(load_plan(PLANS / "traelen.json"), 1.0)
    e, angle = {}, {}
    for name, rig in (("drawing", RIG), ("calibrated", calibrated), ("no turn", unturned)):
        in_soft_rock, params = soft_rock(rig)
        lr = LocalRound(in_soft_rock, plan, "smooth", 1, params, true_rig_seed=3)
        try:
            res = lr.run()
        finally:
            lr.close()
        assert res.status == "done" and res.skipped == []
        rep = build_report(plan, validate_as_drilled(res.as_drilled, "sim"))
        e[name] = rep.summary.mean_e
        angle[name] = np.mean([h.angle_deviation_deg for h in rep.holes])
    assert e["calibrated"] < 0.01 and e["drawing"] > 2 * e["calibrated"], e
    # aimed for the feed's turn under load, the holes point where planned: the same collars,
    # a third of the angle or less
    assert e["no turn"] < 0.01 and angle["calibrated"] < angle["no turn"] / 3, angle


_JSON = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=5), kids, max_size=4)
    ),
    max_leaves=12,
)
_VALID = {
    "targets_on_feed_m": [[0.5, 0.25, 0.15], [2.0, 0.0, 0.35], [3.5, -0.25, 0.15]],
    "sigma_m": 0.001,
    "poses": [
        {
            "readings": [0.1, 0.2, 1.0, 0.0, -0.1, 0.05],
            "targets_m": [[10.0, 1.0, 2.0], [11.0, 1.0, 2.0], [12.0, 1.0, 2.0]],
            "loaded_targets_m": [[10.0, 1.0, 2.0], [11.0, 1.0, 2.0], [12.0, 1.0, 2.0]],
        }
    ],
}


def _paths(doc: object, at: tuple[object, ...] = ()) -> list[tuple[object, ...]]:
    out = [at]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*at, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*at, i))
    return out


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_any_measurement_file_is_read_or_refused_naming_the_file(tmp_path: Path, data) -> None:  # type: ignore[no-untyped-def]
    """A valid measurement file with any one value (any place, the whole file included)
    replaced by any JSON: it is read, or refused with a CalibrationError naming the file;
    never another exception. Read, every array is finite numbers of the expected shape."""
    import copy

    doc = copy.deepcopy(_VALID)
    where = data.draw(st.sampled_from(_paths(doc)))
    value = data.draw(_JSON)
    if where == ():
        doc = value
    else:
        node = doc
        for k in where[:-1]:
            node = node[k]  # type: ignore[index]
        node[where[-1]] = value  # type: ignore[index]
    path = tmp_path / "m.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    try:
        survey = read_survey(path)
    except CalibrationError as e:
        assert str(path) in str(e)
        return
    k = len(survey.targets_on_feed_m)
    assert survey.targets_on_feed_m.shape == (k, 3) and survey.sigma_m > 0
    for m in survey.poses:
        assert m.readings.shape == (6,) and np.all(np.isfinite(m.readings))
        assert m.targets_m.shape == (k, 3) and np.all(np.isfinite(m.targets_m))
        if m.loaded_targets_m is not None:
            assert m.loaded_targets_m.shape == (k, 3)
            assert np.all(np.isfinite(m.loaded_targets_m))


def test_a_survey_with_pressed_poses_survives_its_file_and_one_without_calibrates_as_before(
    surveyed, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    """Saved and read again, the pressed measurements are the same; the same survey without
    them identifies the same joints, and its rig file says the turn was not measured and aims
    along the plan."""
    import dataclasses

    survey, cal = surveyed
    path = tmp_path / "m.json"
    path.write_text(json.dumps(survey.to_json()), encoding="utf-8")
    again = read_survey(path)
    loaded = [m for m in again.poses if m.loaded_targets_m is not None]
    assert len(loaded) == sum(m.loaded_targets_m is not None for m in survey.poses) >= 4
    for a, b in zip(again.poses, survey.poses, strict=True):
        assert np.array_equal(a.targets_m, b.targets_m)
        assert (a.loaded_targets_m is None) == (b.loaded_targets_m is None)
        if a.loaded_targets_m is not None:
            assert np.array_equal(a.loaded_targets_m, b.loaded_targets_m)
    free = [dataclasses.replace(m, loaded_targets_m=None) for m in survey.poses]
    plain = identify(RIG, free, survey.targets_on_feed_m, survey.sigma_m)
    assert plain.feed_tilt is None
    assert np.allclose(plain.values, cal.values)
    text = calibrated_rig_text(DEFAULT_RIG_PATH.read_text(encoding="utf-8"), RIG, plain, "test")
    assert "feed_tilt: not measured" in text
    rig = parse_rig(text)
    assert rig.calibration is not None and rig.calibration.feed_tilt == (0.0, 0.0, 0.0, 0.0)
    d = np.array([0.99, 0.05, 0.05]) / np.linalg.norm([0.99, 0.05, 0.05])
    assert np.array_equal(rig.aimed_axis(d, np.array([11.0, 1.0, 2.0])), d)
