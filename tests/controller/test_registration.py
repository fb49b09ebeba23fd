"""Kabsch registration: exact recovery, noise within the stated bound, degenerate surveys refused."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.errors import SurveyError
from controller.registration import fit_rigid, line_spread_m, transform_points
from controller.rig_model import RigModel, load_rig
from controller.survey import parse_survey, register
from tests.conftest import PLANS

RIG = load_rig()


def _rotation(v: np.ndarray) -> np.ndarray:
    """Rotation matrix from a rotation vector (Rodrigues)."""
    th = float(np.linalg.norm(v))
    if th < 1e-12:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


transforms = st.tuples(
    st.lists(st.floats(-3.1, 3.1), min_size=3, max_size=3),
    st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3),
).map(lambda a: (_rotation(np.array(a[0])), np.array(a[1])))


def _T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


@given(transforms, st.integers(3, 8), st.integers(0, 2**32 - 1))
def test_recovers_any_rigid_transform_exactly(Rt: tuple, n: int, seed: int) -> None:
    R, t = Rt
    rng = np.random.default_rng(seed)
    a = rng.uniform(-5, 5, (n, 3))
    if line_spread_m(a) < 0.5:
        return
    fit = fit_rigid(a, a @ R.T + t, np.full(n, 0.003))
    assert np.allclose(fit.T, _T(R, t), atol=1e-8 * (1 + np.abs(t).max()))
    assert abs(np.linalg.det(fit.T[:3, :3]) - 1) < 1e-12
    assert fit.rms_m < 1e-8 * (1 + np.abs(t).max())


def test_never_a_reflection() -> None:
    a = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    mirrored = a * [1, 1, -1]
    fit = fit_rigid(a, mirrored, np.full(4, 0.003))
    assert np.linalg.det(fit.T[:3, :3]) == pytest.approx(1.0)
    assert fit.rms_m > 0.1


def test_noise_stays_within_the_predicted_bound() -> None:
    """Monte Carlo: the RMS error at far points matches √trace Cov within 10 %."""
    rng = np.random.default_rng(11)
    a = np.array([t.position_m for t in RIG.targets])
    R, t = _rotation(np.array([0.1, -0.2, 1.0])), np.array([30.0, -12.0, 4.0])
    b = a @ R.T + t
    sigma = 0.003
    far = np.array([[11.0, -2.0, 0.7], [11.0, 3.5, 4.0], [0.0, 0.0, 0.0]])
    far_b = far @ R.T + t
    nominal = fit_rigid(a, b, np.full(3, sigma))
    predicted = np.sqrt(np.trace(nominal.point_covariance(far_b), axis1=1, axis2=2))
    errs = []
    for _ in range(3000):
        fit = fit_rigid(a, b + rng.normal(0, sigma, b.shape), np.full(3, sigma))
        errs.append(transform_points(fit.T, far) - far_b)
    observed = np.sqrt(np.mean(np.sum(np.array(errs) ** 2, axis=2), axis=0))
    assert np.allclose(observed, predicted, rtol=0.10)
    assert predicted[0] > 3 * sigma  # 11 m from chassis targets, rotation error is amplified


def _survey(**kw: object) -> dict:
    base = json.loads((PLANS / "face-demo-survey.json").read_text())
    return base | kw


def _reject(doc: dict, rig: RigModel = RIG) -> list[str]:
    with pytest.raises(SurveyError) as e:
        register(parse_survey(json.dumps(doc), "s.json"), rig, "s.json")
    assert str(e.value).startswith("s.json: ")
    return [str(p) for p in e.value.problems]


def test_face_demo_survey_registers() -> None:
    reg = register(parse_survey((PLANS / "face-demo-survey.json").read_bytes()), RIG)
    assert reg.rms_m < 0.005
    assert {t.name for t in reg.targets} == {"R1", "R2", "R3", "F1", "F2", "F3", "F4"}
    assert any("only 3 rig targets" in w for w in reg.warnings)
    assert abs(np.linalg.det(reg.T_rig_plan[:3, :3]) - 1) < 1e-12


def test_fewer_than_three_targets() -> None:
    doc = _survey()
    doc["rig_targets"] = doc["rig_targets"][:2]
    assert _reject(doc) == [
        "rig_targets: 2 target(s); at least 3 needed to fix position and orientation"
    ]


def test_unknown_target_name() -> None:
    doc = _survey()
    doc["rig_targets"][0]["name"] = "R9"
    [p] = _reject(doc)
    assert "target 'R9' matches no target of rig AMV ZETA X (known: R1, R2, R3)" in p


def test_duplicated_target() -> None:
    doc = _survey()
    doc["rig_targets"].append(
        {"name": "R4", "scan": doc["rig_targets"][0]["scan"], "rig": [-3.2, 1.3, 1.1]}
    )
    problems = _reject(doc)
    assert any(
        "targets R1 and R4 are 0.000 m apart in the scanner coordinates: the same target twice? at least 0.05 m expected"
        in p
        for p in problems
    ), problems


def test_repeated_names() -> None:
    doc = _survey()
    doc["face_targets"][1]["name"] = "F1"
    assert "face_targets: repeated target name(s): F1" in _reject(doc)


def test_collinear_targets_give_measure_and_threshold() -> None:
    doc = _survey()
    doc["face_targets"] = [
        {
            "name": f"L{i}",
            "plan": [100.0 + i, 50.0 + 2 * i, 3.0],
            "scan": [i * 1.0, 2.0 * i + 0.001 * (i == 1), 0.0],
        }
        for i in range(3)
    ]
    problems = _reject(doc)
    assert any(
        "targets L0, L1, L2 are nearly collinear: RMS distance from their best-fit line 0.000 m in the scanner coordinates; at least 0.100 m needed"
        in p
        for p in problems
    ), problems


def test_swapped_targets_fail_the_rms_tolerance() -> None:
    doc = _survey()
    a, b = doc["rig_targets"][0], doc["rig_targets"][2]
    a["name"], b["name"] = b["name"], a["name"]
    [p] = _reject(doc)
    assert (
        p.startswith("residuals: RMS residual ")
        and "exceeds the tolerance 0.0100 m: a target misread, swapped or moved?" in p
    )


def test_tolerance_is_configurable() -> None:
    doc = _survey(rms_tolerance_m=0.0005)
    [p] = _reject(doc)
    assert "exceeds the tolerance 0.0005 m" in p
    reg = register(parse_survey(json.dumps(_survey())), RIG, rms_tolerance_m=0.05)
    assert reg.rms_tolerance_m == 0.05


@pytest.mark.parametrize(
    "doc, expected",
    [
        (
            {"rig_targets": [{"name": "R1", "scan": [1, 2, "x"]}]},
            "rig_targets[0] (R1).scan.2: Input should be a valid number",
        ),
        (
            {"rig_targets": [{"name": "R1", "scan": [1, 2, float("nan")]}]},
            "rig_targets[0] (R1).scan.2: Input should be a finite number",
        ),
        (
            {"rig_targets": [], "sigma_m": -1},
            "sigma_m: Input should be greater than or equal to 0.000001",
        ),
        (
            {"rig_targets": [], "rms_tolerance_m": 1e9},  # a survey loosening its own check
            "rms_tolerance_m: Input should be less than or equal to 0.05",
        ),
        ({"face_targets": []}, "rig_targets: Field required"),
        (
            {"rig_targets": [{"name": "R1", "scan": [1, 2, 3], "colour": "red"}]},
            "rig_targets[0] (R1).colour: unknown field",
        ),
    ],
)
def test_bad_survey_file(doc: dict, expected: str) -> None:
    with pytest.raises(SurveyError) as e:
        parse_survey(json.dumps(doc), "s.json")
    assert any(expected in str(p) for p in e.value.problems), e.value.problems


def test_not_json() -> None:
    with pytest.raises(SurveyError, match=r"(?s)s\.json: 1 problem.*not valid JSON"):
        parse_survey(b"{", "s.json")


def test_without_face_targets_the_scanner_frame_is_the_plan_frame() -> None:
    R, t = _rotation(np.array([0.0, 0.0, 0.4])), np.array([100.0, 200.0, 10.0])
    T_plan_rig = _T(R, t)
    targets = [
        {
            "name": tg.name,
            "scan": transform_points(T_plan_rig, np.array([tg.position_m]))[0].tolist(),
        }
        for tg in RIG.targets
    ]
    reg = register(parse_survey(json.dumps({"rig_targets": targets})), RIG)
    assert np.allclose(reg.T_rig_plan, np.linalg.inv(T_plan_rig), atol=1e-9)
    assert reg.face_fit is None
    sig = reg.point_sigma_m(np.array([[100.0, 200.0, 10.0], [110.0, 205.0, 12.0]]))
    assert sig[1] > sig[0] > 0
