"""The CAN contract: strict encoding, decode round trips, resolution, and the DBC's documentation."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.can.codec import JOINT_VALVES, CanCodecError, database, decode, encode


def _signal(name: str):  # type: ignore[no-untyped-def]
    for m in database().messages:
        for s in m.signals:
            if s.name == name:
                return s
    raise KeyError(name)


@given(st.lists(st.integers(-10000, 10000), min_size=4, max_size=4))
def test_valve_commands_round_trip_exactly(values: list[int]) -> None:
    sig = dict(zip(JOINT_VALVES[:4], values, strict=True))
    frame_id, data = encode("ValveCmdBoom", sig)
    name, back = decode(frame_id, data)  # type: ignore[misc]
    assert name == "ValveCmdBoom" and back == sig and len(data) == 8


@given(st.floats(-3.2, 3.2), st.floats(0.0, 2.5))
def test_positions_round_trip_to_resolution(angle: float, ext: float) -> None:
    sig = {
        "pos_boom_slew": angle,
        "pos_boom_lift": -angle,
        "pos_boom_telescope": ext,
        "pos_feeder_rotation": 0.0,
    }
    _, back = decode(*encode("JointPosBoom", sig))  # type: ignore[misc]
    assert all(abs(back[k] - v) <= 0.5e-4 + 1e-12 for k, v in sig.items())


@pytest.mark.parametrize(
    "name, signals, expected",
    [
        (
            "ValveCmdBoom",
            {
                "valve_boom_slew": 10001,
                "valve_boom_lift": 0,
                "valve_boom_telescope": 0,
                "valve_feeder_rotation": 0,
            },
            "ValveCmdBoom: signal valve_boom_slew = 10001 is outside [-10000.0, 10000.0]",
        ),
        (
            "ValveCmdBoom",
            {
                "valve_boom_slew": -20000,
                "valve_boom_lift": 0,
                "valve_boom_telescope": 0,
                "valve_feeder_rotation": 0,
            },
            "valve_boom_slew = -20000 is outside",
        ),
        (
            "ValveCmdBoom",
            {
                "valve_boom_slew": math.nan,
                "valve_boom_lift": 0,
                "valve_boom_telescope": 0,
                "valve_feeder_rotation": 0,
            },
            "valve_boom_slew = nan is outside",
        ),
        (
            "ValveCmdBoom",
            {"valve_boom_slew": 0, "valve_boom_lift": 0, "valve_boom_telescope": 0},
            "signal valve_feeder_rotation missing",
        ),
        (
            "JointPosFeed",
            {
                "pos_feeder_lift": 0,
                "pos_feeder_slew": 0,
                "pos_feeder_telescope": 0,
                "pos_rock_drill": 7.0,
            },
            "pos_rock_drill = 7.0 is outside",
        ),
    ],
)
def test_out_of_range_is_an_error_never_wrapped(name: str, signals: dict, expected: str) -> None:
    with pytest.raises(CanCodecError, match=expected.replace("[", r"\[").replace(".", r"\.")):
        encode(name, signals)


def test_unknown_frame_is_ignored_and_short_frame_is_an_error() -> None:
    assert decode(0x7FF, b"\x00") is None
    with pytest.raises(CanCodecError):
        decode(0x180, b"\x00\x01")


def test_contract_is_documented_and_complete() -> None:
    db = database()
    names = {m.name for m in db.messages}
    assert names == {
        "ValveCmdBoom",
        "ValveCmdFeed",
        "DrillCmd",
        "CtrlHeartbeat",
        "JointPosBoom",
        "JointPosFeed",
        "FeedStatus",
        "MachineStatus",
    }
    for m in db.messages:
        assert m.comment, m.name
        assert m.length <= 8
        for s in m.signals:
            assert s.minimum is not None and s.maximum is not None, s.name
    assert _signal("valve_rock_drill_feed").minimum == -10000
    assert _signal("pos_boom_slew").scale == 0.0001 and _signal("pos_rock_drill").scale == 0.0002


def test_the_dbc_lists_the_axes_in_the_rig_files_joint_order() -> None:
    """Controller and simulator take the axis signals from the DBC: ``valve_<joint>`` and
    ``pos_<joint>`` for every joint of the rig file, in its order, then the rock drill."""
    from controller.can.codec import JOINT_POSITIONS
    from controller.rig_model import load_rig

    rig = load_rig()
    joints = [*rig.joint_names, rig.feeder_telescope.name]
    assert (*(f"valve_{j}" for j in joints), "valve_rock_drill_feed") == JOINT_VALVES
    assert (*(f"pos_{j}" for j in joints), "pos_rock_drill") == JOINT_POSITIONS
