"""The rig file: the packaged ZETA X loads, and every kind of broken file names its field."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pydantic
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller import rig_model
from controller.errors import RigFileError
from controller.rig_model import DEFAULT_RIG_PATH, load_rig, parse_rig

TEXT = DEFAULT_RIG_PATH.read_text(encoding="utf-8")


def test_packaged_rig_is_the_papers_boom() -> None:
    rig = load_rig()
    assert rig.name == "AMV ZETA X"
    assert rig.joint_names == (
        "boom_slew",
        "boom_lift",
        "boom_telescope",
        "feeder_rotation",
        "feeder_lift",
        "feeder_slew",
    )
    assert np.array_equal(rig.screws_s[1], [0.0, 1.0, 0.0, -2.162, 0.0, 0.281])  # (A.3)
    assert np.array_equal(rig.M[:3, 3], [5.63, 0.82, 2.28])  # (A.1)
    assert rig.standoff_m == pytest.approx(4.25)
    assert load_rig() is rig  # parsed once


def test_model_is_frozen() -> None:
    rig = load_rig()
    with pytest.raises(pydantic.ValidationError, match="frozen"):
        rig.name = "other"  # type: ignore[misc]
    with pytest.raises(ValueError):
        rig.screws_s[0, 0] = 5.0


def test_every_assumed_number_has_its_reason() -> None:
    rig = load_rig()
    for j in (*rig.joints, rig.feeder_telescope):
        for f in type(j).assumed_fields:
            assert len(j.assumptions[f]) > 5
    for f in type(rig.feeder).assumed_fields:
        assert rig.feeder.assumptions[f]


@pytest.mark.parametrize(
    "old, new, expected",
    [
        ("max = 2.5", "max = -1.0", "joints[2] (boom_telescope): max must be greater than min"),
        (
            'jerk_max = "0.50 m/s³"',
            "",
            "feeder_telescope: jerk_max: the paper does not give this number",
        ),
        (
            "origin_m = [5.629, 0.823, 2.182]",
            "origin_m = [5.629, 0.83, 2.182]",
            "joints[5] (feeder_slew): origin_m: not on the joint axis (off by 0.007 m)",
        ),
        (
            "velocity_max = 0.15",
            'velocity_max = "fast"',
            "joints[0] (boom_slew).velocity_max: Input should be a valid number",
        ),
        (
            "screw = [0.0, 0.0, 1.0, 0.198, -0.110, 0.0]",
            "screw = [0.0, 0.0, 2.0, 0.198, -0.110, 0.0]",
            "joints[0] (boom_slew): screw: a revolute axis needs |ω| = 1",
        ),
        (
            "screw = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]",
            "screw = [0.0, 0.1, 0.0, 1.0, 0.0, 0.0]",
            "joints[2] (boom_telescope): screw: a prismatic axis needs ω = 0 and |v| = 1",
        ),
        ("schema_version = 1", "schema_version = 7", "schema_version: Input should be 1"),
        (
            "slew_to_front_m = 3.95",
            "slew_to_front_m = -3.95",
            "feeder.slew_to_front_m: Input should be greater than 0",
        ),
        (
            'name = "boom_lift"',
            'name = "boom_slew"',
            "joints: names must be unique (repeated: boom_slew)",
        ),
        (
            "approach_clearance_m = 0.30\n",
            "approach_clearance_m = 2.0\n",
            "feeder.approach_clearance_m: larger than feeder_telescope.max",
        ),
        (
            "rotation = [[1.0, 0.0, 0.0]",
            "rotation = [[-1.0, 0.0, 0.0]",
            "home: rotation: must be a rotation matrix",
        ),
        ("[ik]\n", "[ik]\nbogus = 1\n", "ik.bogus: Extra inputs are not permitted"),
        (
            "min = -0.70\n",
            "min = -0.70\nmin_deg = 3\n",
            "joints[0] (boom_slew).min_deg: Extra inputs are not permitted",
        ),
    ],
)
def test_broken_rig_file_names_the_field(old: str, new: str, expected: str) -> None:
    assert old in TEXT
    with pytest.raises(RigFileError) as e:
        parse_rig(TEXT.replace(old, new, 1), "broken.toml")
    assert f"broken.toml: {expected}" in str(e.value)


def test_assumption_for_a_field_that_does_not_exist() -> None:
    text = TEXT.replace("[feeder.assumptions]\n", '[feeder.assumptions]\nlength = "guess"\n')
    with pytest.raises(
        RigFileError, match=r"feeder: assumptions\.length: no such field to explain"
    ):
        parse_rig(text, "x.toml")


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(RigFileError, match=r"bad\.toml: not valid TOML"):
        parse_rig("joints = [", "bad.toml")
    with pytest.raises(RigFileError, match="cannot read rig file"):
        load_rig(tmp_path / "nope.toml")


def test_move_tolerance_carries_each_joints_unit() -> None:
    """θ_tol per joint: the revolute tolerance (rad) on revolute joints, the prismatic one (m) on
    the boom telescope; a file that states them differently gets them where they belong."""
    text = TEXT.replace("prismatic_tolerance_m = 0.0005", "prismatic_tolerance_m = 0.002")
    rig = parse_rig(text)
    kinds = [j.type for j in rig.joints]
    assert kinds.count("prismatic") == 1
    for tol, kind in zip(rig.joint_tolerance, kinds, strict=True):
        assert tol == (0.002 if kind == "prismatic" else 0.0005)


def test_ik_table_and_solver_settings_hold_the_same_fields() -> None:
    """``[ik]`` (checked, with reasons) becomes the solver's settings field by field."""
    import dataclasses

    from controller.kinematics import IKSettings, StopRule
    from controller.rig_model import IKConfig

    solver = {f.name for f in dataclasses.fields(IKSettings)} - {"stop"}
    table = set(IKConfig.model_fields) - {"assumptions"}
    assert solver == table
    rig = load_rig()
    s = rig.ik_settings(StopRule.TWIST)
    assert s.stop == StopRule.TWIST
    assert all(getattr(s, name) == getattr(rig.ik, name) for name in table)


def test_a_rig_file_with_the_old_tolerance_says_what_replaced_it() -> None:
    old = TEXT.replace(
        "revolute_tolerance_rad = 0.0005\nprismatic_tolerance_m = 0.0005\n",
        "joint_tolerance = 0.0005\n",
    )
    with pytest.raises(RigFileError, match="joint_tolerance: renamed; give revolute_tolerance_rad"):
        parse_rig(old, "old.toml")


def test_a_rig_file_made_before_a_field_existed_says_where_to_get_it() -> None:
    """A calibrated copy of an older rig file lacks the fields added since: the error names the
    file and the field, and says the packaged file has it with its reason."""
    text = DEFAULT_RIG_PATH.read_text(encoding="utf-8").replace("contact_creep_m_s = 0.006\n", "")
    with pytest.raises(RigFileError) as err:
        parse_rig(text, "var/calibrated-rig.toml")
    assert str(err.value) == (
        "var/calibrated-rig.toml: control.contact_creep_m_s: Field required "
        "(the packaged zeta_x.toml has it, with its reason: copy both)"
    )


@pytest.mark.parametrize(
    "old, new, says",
    [
        ("contact_creep_m_s = 0.006\n", "contact_creep_m_s = 0.06\n", "contact_creep_m_s <="),
        (
            "approach_fast_m_s = 0.15\n",
            "approach_fast_m_s = 0.02\n",
            "contact_creep_m_s <= approach_slow_m_s <= approach_fast_m_s expected, got 0.006, 0.03, 0.02",
        ),
        (
            "contact_creep_zone_m = 0.015\n",
            "contact_creep_zone_m = 0.08\n",
            "contact_creep_zone_m <=",
        ),
        (
            "approach_scanned_m_s = 0.20\n",
            "approach_scanned_m_s = 0.10\n",
            "approach_fast_m_s <= approach_scanned_m_s expected \\(a scan makes the approach no "
            "slower\\), got 0.15 and 0.1",
        ),
    ],
)
def test_the_feed_must_slow_down_towards_the_rock(old: str, new: str, says: str) -> None:
    text = DEFAULT_RIG_PATH.read_text(encoding="utf-8")
    assert old in text
    with pytest.raises(RigFileError, match=f"x.toml: control: {says}"):
        parse_rig(text.replace(old, new), "x.toml")


def test_the_scans_approach_is_no_faster_than_the_feeder_telescope_can_run() -> None:
    text = DEFAULT_RIG_PATH.read_text(encoding="utf-8")
    fast = text.replace("approach_scanned_m_s = 0.20\n", "approach_scanned_m_s = 0.25\n")
    with pytest.raises(RigFileError) as err:
        parse_rig(fast, "x.toml")
    assert str(err.value) == (
        "x.toml: control.approach_scanned_m_s: 0.25 m/s is faster than the feeder telescope's "
        "velocity_max (0.2 m/s)"
    )
    # a rig file without it approaches at its fast speed, scan or not
    assert (
        parse_rig(
            text.replace("approach_scanned_m_s = 0.20\n", ""), "x.toml"
        ).control.approach_scanned_m_s
        is None
    )


@settings(max_examples=150, deadline=None)
@given(
    lag_s=st.floats(0.02, 0.6),
    zone_m=st.floats(0.015, 0.15),
    fast_m_s=st.floats(0.05, 0.2),
    unscanned_m=st.floats(0.15, 0.3),
    with_scan_speed=st.booleans(),
)
def test_a_slow_zone_shorter_than_the_feed_coasts_into_it_is_refused(
    lag_s: float, zone_m: float, fast_m_s: float, unscanned_m: float, with_scan_speed: bool
) -> None:
    """Through a first-order valve lag τ a feed slowed from v to the zone's speed at the zone's
    edge runs (v − v_zone) τ farther: the scanned zone must hold that and the scan's 4 mm (v
    what is left of the scan's speed after its step down, where it has one), the unscanned one
    that, whatever the valve lag measured at commissioning."""
    text = (
        DEFAULT_RIG_PATH.read_text(encoding="utf-8")
        .replace("valve_lag_s = 0.2\n", f"valve_lag_s = {lag_s!r}\n")
        .replace(
            "approach_slow_zone_scanned_m = 0.03\n", f"approach_slow_zone_scanned_m = {zone_m!r}\n"
        )
        .replace("approach_slow_zone_m = 0.15\n", f"approach_slow_zone_m = {unscanned_m!r}\n")
        .replace("approach_fast_m_s = 0.15\n", f"approach_fast_m_s = {fast_m_s!r}\n")
    )
    if not with_scan_speed:
        text = text.replace("approach_scanned_m_s = 0.20\n", "")
    v_in = rig_model.scan_speed_at_zone_m_s(0.2, fast_m_s) if with_scan_speed else fast_m_s
    short = [
        name
        for name, zone, v, margin in (
            ("approach_slow_zone_m", unscanned_m, fast_m_s, 0.0),
            ("approach_slow_zone_scanned_m", zone_m, v_in, 0.004),
        )
        if zone < (v - 0.03) * lag_s + margin
    ]
    if not short:
        assert parse_rig(text, "x.toml").control.approach_slow_zone_scanned_m == zone_m
        return
    with pytest.raises(RigFileError) as err:
        parse_rig(text, "x.toml")
    said = str(err.value)
    assert said.startswith(f"x.toml: control.{short[0]}: ") and "valve_lag_s" in said, said
    assert ("plus the scan's 4 mm" in said) == (short[0] == "approach_slow_zone_scanned_m")


def test_what_is_left_of_the_scans_speed_at_the_zone_is_the_lags_own() -> None:
    """The scan's speed stepped down three valve lags (at the fast speed) before the zone: what
    is left of it at the zone's edge, by the closed form, against the lag integrated (1e-5 s
    steps), at several lags (τ drops out: 7 % of the step for 0.20 → 0.15 m/s)."""
    for lag in (0.1, 0.2, 0.3):
        v, x, dt = 0.2, 0.0, 1e-5
        while x < 3 * lag * 0.15:
            v += (0.15 - v) * dt / lag
            x += v * dt
        assert rig_model.scan_speed_at_zone_m_s(0.2, 0.15) == pytest.approx(v, abs=2e-5)
    left = (rig_model.scan_speed_at_zone_m_s(0.2, 0.15) - 0.15) / 0.05
    assert left == pytest.approx(0.068, abs=0.001)
    assert rig_model.scan_speed_at_zone_m_s(0.15, 0.15) == 0.15  # no step: the fast speed


def test_at_the_zones_least_length_the_worst_touch_is_the_same_at_any_valve_lag() -> None:
    """What the rule buys, integrated through the lag (1e-5 s steps): for each lag the least
    scanned zone the rig file check takes, and 1 mm less refused; with the least, a rock 4 mm
    nearer than the scan says is met at the same multiple of the slow speed at every lag (the
    closed form: v_zone s = Δ e^(−s), met at v_zone (1 + s); 2.2× for 0.1534 → 0.03 m/s), and
    the drawing's 3 cm kept at a slower valve is met harder."""
    text = DEFAULT_RIG_PATH.read_text(encoding="utf-8")
    c = load_rig().control
    assert c.approach_scanned_m_s is not None
    v_in = rig_model.scan_speed_at_zone_m_s(c.approach_scanned_m_s, c.approach_fast_m_s)
    slow = c.approach_slow_m_s

    def touch_m_s(lag_s: float, zone_m: float) -> float:
        v, x, dt = v_in, 0.0, 1e-5
        while x < zone_m - 0.004:
            v += (slow - v) * dt / lag_s
            x += v * dt
        return v

    def least_zone_m(lag_s: float) -> float:
        at = text.replace("valve_lag_s = 0.2\n", f"valve_lag_s = {lag_s}\n")
        for mm in range(15, 80):  # the least whole millimetre the check takes
            try:
                parse_rig(
                    at.replace(
                        "approach_slow_zone_scanned_m = 0.03\n",
                        f"approach_slow_zone_scanned_m = {mm / 1000}\n",
                    ),
                    "x",
                )
            except RigFileError:
                continue
            exact = (v_in - slow) * lag_s + 0.004
            assert (mm - 1) / 1000 < exact <= mm / 1000, (lag_s, mm, exact)  # 1 mm less: refused
            return exact
        raise AssertionError(f"no zone up to 8 cm taken at a {lag_s} s lag")

    s = 1.0
    for _ in range(30):  # Newton on s e^s = Δ / v_zone
        s -= (s * math.exp(s) - (v_in - slow) / slow) / ((1 + s) * math.exp(s))
    for lag in (0.1, 0.2, 0.3, 0.4):
        touch = touch_m_s(lag, least_zone_m(lag))
        assert touch / slow == pytest.approx(1 + s, abs=0.01)
        assert 2.1 < 1 + s < 2.3
    assert touch_m_s(0.3, 0.03) > 1.2 * touch_m_s(0.3, least_zone_m(0.3))


def test_the_drawings_zones_hold_the_coast_of_its_valve_lag_and_a_slower_valve_is_refused() -> None:
    text = DEFAULT_RIG_PATH.read_text(encoding="utf-8")
    assert parse_rig(text, "x.toml").control.approach_slow_zone_scanned_m == 0.03
    slower = text.replace("valve_lag_s = 0.2\n", "valve_lag_s = 0.3\n")
    with pytest.raises(RigFileError) as err:
        parse_rig(slower, "x.toml")
    assert str(err.value) == (
        "x.toml: control.approach_slow_zone_scanned_m: 0.03 m is shorter than the feed's coast "
        "through the valves' lag, (0.1534 - 0.03) m/s x safety.valve_lag_s 0.3 s = 0.0370 m, "
        "plus the scan's 4 mm: at least 0.0410 m expected (or a shorter valve lag)"
    )
    longer = slower.replace(
        "approach_slow_zone_scanned_m = 0.03\n", "approach_slow_zone_scanned_m = 0.042\n"
    )
    assert parse_rig(longer, "x.toml").safety.valve_lag_s == 0.3
    # without a scan the slow zone must hold the coast alone (no scan's error: no scan)
    unscanned = text.replace("approach_slow_zone_m = 0.15\n", "approach_slow_zone_m = 0.02\n")
    unscanned = unscanned.replace(
        "approach_slow_zone_scanned_m = 0.03\n", "approach_slow_zone_scanned_m = 0.02\n"
    )
    with pytest.raises(RigFileError) as err:
        parse_rig(unscanned, "x.toml")
    assert str(err.value) == (
        "x.toml: control.approach_slow_zone_m: 0.02 m is shorter than the feed's coast through "
        "the valves' lag, (0.15 - 0.03) m/s x safety.valve_lag_s 0.2 s = 0.0240 m: at least "
        "0.0240 m expected (or a shorter valve lag)"
    )


_TILT = st.floats(-3e-3, 3e-3, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    tilt=st.tuples(_TILT, _TILT, _TILT, _TILT),
    yaw=st.floats(-0.6, 0.6),
    pitch=st.floats(-0.4, 0.4),
    collar=st.tuples(st.floats(8.0, 14.0), st.floats(-4.0, 4.0), st.floats(0.0, 6.0)),
)
def test_aiming_for_the_feed_forces_turn_drills_the_planned_axis(
    tilt: tuple[float, float, float, float],
    yaw: float,
    pitch: float,
    collar: tuple[float, float, float],
) -> None:
    """Any calibrated turn under load (up to 3 mrad per metre of lever, 3 mrad offsets), any
    axis within 34° of the tunnel's and 23° of level, any collar: the axis aimed for, bent by
    the model's turn, is the planned axis; and the model turns the axis by what it says (to
    first order)."""
    rig = load_rig()
    cal = {
        "zero": [0.0] * 6,
        "scale": [1.0] * 6,
        "droop": [0.0] * 4,
        "poses": 1,
        "residual_rms_m": 0.0,
    }
    rig = rig.model_copy(update={"calibration": rig_model.CalibrationTable(**cal, feed_tilt=tilt)})
    d = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
    c = np.array(collar)
    x = rig.aimed_axis(d, c)
    assert np.linalg.norm(rig.drilling_axis(x, c) - d) < 1e-9
    turn = rig.feed_tilt_rad(x, c)
    # x × x' is the turn across the axis (to first order: the turn is a few mrad)
    across = turn - (turn @ x) * x
    assert np.linalg.norm(np.cross(x, rig.drilling_axis(x, c)) - across) <= turn @ turn + 1e-12


def test_an_uncalibrated_rig_aims_along_the_plan() -> None:
    rig = load_rig()
    d = np.array([0.99, 0.1, 0.05]) / np.linalg.norm([0.99, 0.1, 0.05])
    assert np.array_equal(rig.aimed_axis(d, np.array([11.0, 0.0, 2.0])), d)
    assert np.array_equal(rig.drilling_axis(d, np.array([11.0, 0.0, 2.0])), d)


@pytest.mark.parametrize("field", ["feed_tilt", "droop"])
def test_a_calibration_that_is_not_a_number_is_refused_naming_the_field(field: str) -> None:
    table = {"feed_tilt": "[0.001, 0.0, 0.0, 0.0]", "droop": "[0.0, 0.0, 0.0, 0.0]"}
    table[field] = "[nan, 0.0, 0.0, 0.0]"
    text = (
        DEFAULT_RIG_PATH.read_text(encoding="utf-8")
        + "\n[calibration]\nzero = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n"
        + "scale = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n"
        + "".join(f"{k} = {v}\n" for k, v in table.items())
        + "poses = 20\nresidual_rms_m = 0.001\n"
    )
    with pytest.raises(RigFileError, match=f"calibration.{field}"):
        parse_rig(text, "cal.toml")


def test_the_feed_reserve_leaves_the_telescope_room_for_the_rock_and_needs_its_reason() -> None:
    text = DEFAULT_RIG_PATH.read_text(encoding="utf-8")
    assert load_rig().control.feed_reserve_m == 0.30
    big = text.replace("feed_reserve_m = 0.30\n", "feed_reserve_m = 0.55\n")
    with pytest.raises(RigFileError) as err:
        parse_rig(big, "x.toml")
    assert str(err.value).startswith(
        "x.toml: control.feed_reserve_m: 0.55 m with the approach clearance (0.3 m) takes more "
        "than half the feeder telescope's 1.6 m"
    )
    reason = next(line for line in text.splitlines() if line.startswith('feed_reserve_m = "'))
    with pytest.raises(RigFileError, match="feed_reserve_m: the paper does not give this number"):
        parse_rig(text.replace(reason + "\n", ""), "x.toml")
    # a rig file without it drills from the nominal standoff
    without = parse_rig(text.replace("feed_reserve_m = 0.30\n", ""), "x.toml")
    assert without.control.feed_reserve_m is None
