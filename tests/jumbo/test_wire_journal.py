"""The Zenoh message schema (version and shape refused with a reason) and the journal (replay,
torn tail, restore without drilling a finished hole again)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from controller import wire
from controller.journal import Journal, JournalError
from controller.rig_model import load_rig
from controller.sequencer import HoleTarget, Phase, Sequencer
from controller.wire import SchemaError
from jumbo.localround import LocalRound
from tests.conftest import short_plan

RIG = load_rig()
HOLE = {"id": "1", "collar": [11.0, 0.5, 2.0], "toe": [15.0, 0.5, 2.0]}


def test_messages_round_trip() -> None:
    msg = wire.StartCmd(round_id="R-1", holes=(wire.HoleIn(**HOLE),))  # type: ignore[arg-type]
    assert wire.parse(wire.StartCmd, wire.dump(msg)) == msg


@pytest.mark.parametrize(
    "raw, expected",
    [
        (
            b'{"v": 2, "round_id": "R"}',
            "RoundCmd: message version 2 is not supported (this rig speaks version 1)",
        ),
        (b'{"round_id": ""}', "RoundCmd: round_id: String should have at least 1 character"),
        (b'{"round_id": "R", "extra": 1}', "RoundCmd: extra: Extra inputs are not permitted"),
        (b"not json", "RoundCmd: not JSON"),
        (b"[1, 2]", "RoundCmd: expected a JSON object"),
        (b'{"round_id": "R; rm -rf /"}', "RoundCmd: round_id: String should match pattern"),
    ],
)
def test_bad_messages_are_refused_with_a_reason(raw: bytes, expected: str) -> None:
    with pytest.raises(SchemaError) as e:
        wire.parse(wire.RoundCmd, raw)
    assert str(e.value).startswith(expected)


def test_start_needs_finite_points() -> None:
    bad = json.dumps({"round_id": "R", "holes": [{**HOLE, "toe": [15.0, "x", 2.0]}]})
    with pytest.raises(
        SchemaError, match=r"StartCmd: holes\.0\.toe\.1: Input should be a valid number"
    ):
        wire.parse(wire.StartCmd, bad)


def test_journal_replay_and_torn_tail(tmp_path: Path) -> None:
    j = Journal(tmp_path / "j")
    j.append({"kind": "round_started", "round": "R", "holes": [HOLE, {**HOLE, "id": "2"}]})
    j.append({"kind": "hole_started", "hole": "1"})
    j.append({"kind": "hole_drilled", "hole": "1"})
    j.append({"kind": "hole_started", "hole": "2"})
    j.close()
    with open(tmp_path / "j", "a") as f:
        f.write('{"kind": "hole_dri')  # killed mid-write
    st = Journal.replay(tmp_path / "j")
    assert st.active and st.round_id == "R" and st.drilled == ["1"] and st.in_progress == "2"
    (tmp_path / "k").write_text('{"kind": "round_started"\n{"kind": "x"}\n')
    with pytest.raises(JournalError, match="line 1 is not a journal record"):
        Journal.replay(tmp_path / "k")
    assert not Journal.replay(tmp_path / "missing").active


def test_restored_round_comes_back_paused_and_skips_finished_holes() -> None:
    """Drill hole 1, 'kill' the controller (drop it), restore a new one from its journal events."""
    lr = LocalRound(RIG, short_plan(2), "smooth", 1)
    try:
        lr.run_for(0.2)
        lr.start()
        seq = lr.loop.seq
        end = lr.t_s + 200
        while "1" not in seq.drilled:
            assert lr.t_s < end
            lr.step()
        events = lr.loop.drain_events()
        st_holes = next(e for e in events if e.kind == "round_started").record()["holes"]
        fresh = Sequencer(RIG)
        holes = [HoleTarget(h["id"], tuple(h["collar"]), tuple(h["toe"])) for h in st_holes]
        fresh.restore("round-1", holes, ["1"], [])
        assert fresh.phase == Phase.PAUSED and fresh.drilled == ["1"]
        assert [h.id for h in fresh.holes] == ["2"]
        lr.loop.seq = fresh
        fresh.resume()
        end = lr.t_s + 200
        while fresh.phase != Phase.DONE:
            assert lr.t_s < end and fresh.phase != Phase.FAULT, fresh.fault_reason
            lr.step()
        lr.sim.finish_hole()
        assert fresh.drilled == ["1", "2"]
        # Two holes in the rock: hole 1 (before the restart) once, hole 2 once; nothing twice.
        assert len(lr.sim.drilled) == 2
        from sim.survey import as_drilled

        ids = [
            h["id"] for h in as_drilled(lr.sim.drilled, ["1", "2"], lr.plan.collars_m())["holes"]
        ]
        assert ids == ["1", "2"]
    finally:
        lr.close()
