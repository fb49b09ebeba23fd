"""The control loop's view of the machine when its cycles come late: the frames of several
machine cycles drained at once still place the feeder front's touch where it happened, and a
touch whose cycle lost its JointPosFeed is not known rather than placed at an older reading.

The machine here is a second CAN port on the same virtual bus sending the rig's own frames, in
the DBC's order per cycle (positions, FeedStatus, then MachineStatus)."""

from __future__ import annotations

import uuid

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from controller.can.bus import CanConfig, CanPort
from controller.can.codec import JOINT_POSITIONS
from controller.control_loop import ControlLoop
from controller.rig_model import load_rig

RIG = load_rig()

cycles = st.lists(
    st.tuples(st.floats(0.0, 3.0, allow_nan=False), st.booleans(), st.booleans()),
    min_size=1,
    max_size=30,
)
"""Per machine cycle: the telescope's reading, the contact switch, its JointPosFeed lost."""


@settings(max_examples=200, deadline=None)
@given(cycles=cycles, chunks=st.lists(st.integers(1, 12), min_size=1, max_size=30))
# CI found it: the machine's first two cycles count alike (the first MachineStatus starts the
# count), so a lost JointPosFeed in the second took the first's reading
@example(cycles=[(0.0, False, False), (1.0, True, True)], chunks=[2])
@example(cycles=[(0.0, False, False), (1.0, True, True)], chunks=[1, 1])
def test_the_touch_is_the_reading_of_the_cycle_whose_switch_closed_however_late_it_is_read(
    cycles: list[tuple[float, bool, bool]], chunks: list[int]
) -> None:
    channel = f"loop-{uuid.uuid4().hex[:8]}"
    machine, port = CanPort(CanConfig("virtual", channel)), CanPort(CanConfig("virtual", channel))
    loop = ControlLoop(RIG, port)
    try:
        touch: float | None = None
        closed = False
        k, t_s, alive = 0, 0.0, 0
        for n in chunks:
            for q7_m, contact, lost in cycles[k : k + n]:  # sent since the loop last looked
                q = dict.fromkeys(JOINT_POSITIONS, 0.0) | {"pos_feeder_telescope": q7_m}
                machine.send("JointPosBoom", {s: q[s] for s in JOINT_POSITIONS[:4]})
                if not lost:
                    machine.send("JointPosFeed", {s: q[s] for s in JOINT_POSITIONS[4:]})
                machine.send("FeedStatus", {"feed_pressure": 0.0, "feeder_contact": int(contact)})
                alive = (alive + 1) % 256
                machine.send(
                    "MachineStatus",
                    {"estop": 0, "hydraulics_on": 1, "auto_mode": 1, "rig_alive": alive},
                )
                if contact and not closed:
                    touch = np.nan if lost else q7_m  # lost: not known, never an older one
                elif not contact:
                    touch = None
                closed = contact
            k += n
            t_s += 0.01
            loop.exchange(t_s, lambda fb: loop.last_outputs)
            fb = loop.feedback(t_s)
            assert fb.contact == closed
            if touch is None:
                assert fb.q7_at_contact_m is None
            else:
                assert fb.q7_at_contact_m is not None
                assert np.isclose(fb.q7_at_contact_m, touch, atol=1e-4, equal_nan=True)
            if k >= len(cycles):
                break
    finally:
        machine.close()
        port.close()
