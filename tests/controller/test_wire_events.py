"""Every event kind has its typed payload, and an event whose data is not its kind's is refused."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller import wire
from controller.rig_model import load_rig
from controller.sequencer import HoleTarget, Sequencer
from controller.wire import SchemaError
from tests.conftest import ready_feedback


def test_every_kind_has_its_payload_model() -> None:
    assert set(wire.EVENT_DATA) == set(wire.EventKind)
    for kind, model in wire.EVENT_DATA.items():
        assert model.kind == kind


def _event(kind: str, data: object) -> bytes:
    return json.dumps(
        {"v": 1, "rig_id": "r1", "seq": 1, "kind": kind, "t_s": 0.0, "data": data}
    ).encode()


def test_an_event_whose_data_is_not_its_kinds_is_refused() -> None:
    good = wire.parse(wire.Event, _event("hole_skipped", {"hole": "3", "reason": "far"}))
    assert good.payload == wire.HoleSkipped(hole="3", reason="far")
    with pytest.raises(
        SchemaError, match=r"data\.hole: Field required \(not a hole_drilled event\)"
    ):
        wire.parse(wire.Event, _event("hole_drilled", {"reason": "forged"}))
    with pytest.raises(SchemaError, match=r"data\.extra: Extra inputs are not permitted"):
        wire.parse(wire.Event, _event("estop", {"reason": "x", "extra": 1}))
    with pytest.raises(SchemaError, match="Event: kind"):
        wire.parse(wire.Event, _event("hole_teleported", {}))


@given(
    kind=st.sampled_from(sorted(wire.EventKind)),
    data=st.dictionaries(
        st.sampled_from(["hole", "reason", "phase", "round", "e_m", "joints", "x"]),
        st.one_of(st.text(max_size=5), st.floats(), st.lists(st.floats(), max_size=4)),
        max_size=4,
    ),
)
def test_arbitrary_event_data_parses_to_its_kind_or_is_refused(kind: str, data: dict) -> None:
    """Whatever the data, parse gives an event whose payload is its kind's model, or refuses it."""
    try:
        ev = wire.parse(wire.Event, _event(kind, data))
    except SchemaError:
        return
    assert isinstance(ev.payload, wire.EVENT_DATA[ev.kind])


def test_the_sequencer_emits_only_payloads_the_wire_accepts() -> None:
    """Start, e-stop, reset, abort: each event goes through ``Event`` and back unchanged."""
    rig = load_rig()
    seq = Sequencer(rig)
    fb = ready_feedback()
    seq.start("R1", [HoleTarget("1", (11.0, 0.5, 2.0), (15.0, 0.5, 2.0))])
    for k in range(5):
        seq.tick(0.01 * k, fb, 0.0)
    seq.estop("test")
    seq.tick(0.06, fb, 0.0)
    seq.reset(machine_estop=False)
    seq.abort()
    kinds = [e.kind for e in seq.events]
    assert (
        kinds[:2] == ["phase", "round_started"]
        and "estop" in kinds
        and kinds[-1] == "round_aborted"
    )
    for n, e in enumerate(seq.events):
        ev = wire.Event(
            rig_id="r1", seq=n, kind=e.kind, t_s=e.t_s, data=e.data.model_dump(mode="json")
        )
        back = wire.parse(wire.Event, wire.dump(ev))
        assert back.payload == e.data
