"""The rig's log line for a late heartbeat tells a stalled supervisor from a slow receiver."""

from hypothesis import given
from hypothesis import strategies as st

from controller.link import HEARTBEAT_GAP_LOGGED_S, heartbeat_gap


@given(
    prev_rx=st.floats(0, 1e6),
    gap=st.floats(0, 30),
    prev_seq=st.integers(0, 10**9),
    step=st.integers(-5, 100),
)
def test_a_gap_is_named_only_past_the_limit_and_says_how_many_beats_were_lost(
    prev_rx: float, gap: float, prev_seq: int, step: int
) -> None:
    seq = max(0, prev_seq + step)
    note = heartbeat_gap(prev_rx, prev_seq, prev_rx + gap, seq)
    if (prev_rx + gap) - prev_rx <= HEARTBEAT_GAP_LOGGED_S:
        assert note is None
        return
    assert note is not None and f"seq {prev_seq} to {seq}" in note
    missed = seq - prev_seq - 1
    if missed > 0:
        assert f"{missed} missed" in note and "stopped sending" in note
    elif missed == 0:
        assert "none missed" in note and "sent late" in note and "came late" in note
    else:
        assert "new supervisor" in note


def test_the_first_beat_is_never_late() -> None:
    assert heartbeat_gap(None, -1, 123.0, 0) is None
