"""The simulated rig's physics: valves, lag, drift, encoders, droop, the rock face, slip, faults."""

from __future__ import annotations

import numpy as np
import pytest

from controller.plans import load_plan
from sim.boom import load_boom
from sim.face import build_face
from sim.params import load_params
from sim.rig import SimRig
from tests.conftest import PLANS

P = load_params()
BOOM = load_boom(P.deflection)
PLAN = load_plan(PLANS / "traelen.json")


def _rig(face: str = "smooth", seed: int = 1) -> SimRig:
    rig = SimRig(
        BOOM, build_face(PLAN.collars_m(), PLAN.toes_m(), face, P.face, seed), P, seed=seed
    )  # type: ignore[arg-type]
    return rig


def _run(rig: SimRig, valves: list[float], seconds: float) -> None:
    for _ in range(round(seconds / P.dt_s)):
        rig.controller_alive(int(rig.t_s * 100) % 256, motion_enable=True)
        rig.set_valves(np.array(valves, dtype=float))
        rig.step(P.dt_s)


def test_deadband_no_motion_and_full_valve_saturates() -> None:
    rig = _rig()
    _run(rig, [400, 0, 0, 0, 0, 0, 0, 0], 2.0)  # 4 % < 5 % deadband
    assert abs(rig.q[0]) < 1e-9
    _run(rig, [10000, 0, 0, 0, 0, 0, 0, 0], 3.0)
    v_full = BOOM.valve_velocity_max[0] * P.valves.velocity_scale
    assert rig.v[0] == pytest.approx(v_full, rel=1e-3)
    _run(rig, [10000 * 3, 0, 0, 0, 0, 0, 0, 0], 0.2)  # clipped to the valve travel
    assert rig.v[0] == pytest.approx(v_full, rel=1e-3)


def test_first_order_lag() -> None:
    rig = _rig()
    _run(rig, [0, 0, 10000, 0, 0, 0, 0, 0], P.valves.lag_s)
    v_full = BOOM.valve_velocity_max[2] * P.valves.velocity_scale
    assert rig.v[2] == pytest.approx(v_full * (1 - np.exp(-1)), rel=0.05)


def test_boom_lift_sags_with_the_valve_closed() -> None:
    rig = _rig()
    _run(rig, [0] * 8, 10.0)
    assert rig.q[1] == pytest.approx(P.valves.drift[1] * 10.0, rel=0.05)
    assert rig.q[0] == 0.0


def test_encoders_quantise_and_add_noise() -> None:
    rig = _rig()
    rig.q[:] = 0.123456
    qs = np.array([rig.sensors().q for _ in range(200)])
    assert np.allclose(qs / P.encoders.resolution, np.round(qs / P.encoders.resolution))
    assert qs[:, 0].std() > 0 and abs(qs[:, 0].mean() - 0.123456) < 2e-5


def test_droop_grows_with_reach_and_is_not_in_the_encoders() -> None:
    short, short5 = BOOM.droop_rad(np.array([0, 0, 0.0, 0, 0, 0, 0]))
    long, long5 = BOOM.droop_rad(np.array([0, 0, 2.0, 0, 0, 0, 0]))
    assert 0 < short < long and short5 == long5 > 0  # the feed's own droop: not the boom's length
    assert BOOM.droop_rad(np.array([0, 0, 0.0, 0, 1.2, 0, 0]))[1] < short5  # feed tilted: less
    T = BOOM.pose(np.array([0, 0, 1.5, 0, 0, 0]))
    assert T[2, 3] < 2.28  # the tip sits lower than the nominal model says


def test_smooth_face_passes_through_the_collars_rough_face_does_not() -> None:
    smooth = build_face(PLAN.collars_m(), PLAN.toes_m(), "smooth", P.face, 1)
    rough = build_face(PLAN.collars_m(), PLAN.toes_m(), "rough", P.face, 1)
    devs_s, devs_r = [], []
    for c, t in zip(PLAN.collars_m(), PLAN.toes_m(), strict=True):
        d = (t - c) / np.linalg.norm(t - c)
        hs, hr = smooth.hit(c - 1.0 * d, d), rough.hit(c - 1.0 * d, d)
        assert hs is not None and hr is not None
        devs_s.append(abs(hs[0] - 1.0))
        devs_r.append(abs(hr[0] - 1.0))
    assert max(devs_s) < 0.01
    assert max(devs_r) > 0.02


def test_same_seed_same_face_other_seed_other_face() -> None:
    a = build_face(PLAN.collars_m(), PLAN.toes_m(), "rough", P.face, 5)
    b = build_face(PLAN.collars_m(), PLAN.toes_m(), "rough", P.face, 5)
    c = build_face(PLAN.collars_m(), PLAN.toes_m(), "rough", P.face, 6)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert not np.array_equal(a.mesh.vertices, c.mesh.vertices)


def test_slip_on_a_steep_facet_grows_with_contact_speed() -> None:
    rig = _rig()
    x = rig.pose()[:3, 0]
    steep = -np.array([np.cos(0.6), np.sin(0.6), 0.0])  # a facet tilted 34° about z
    slips = []
    for v in (0.03, 0.15):
        rig._slip[:] = 0
        rig._slip_on_contact(steep, v)
        slips.append(np.linalg.norm(rig._slip))
        assert abs(rig._slip @ x) < 1e-12  # sideways only
    assert 0 < slips[0] < slips[1]
    rig._slip[:] = 0
    rig._slip_on_contact(-x, 0.15)  # a facet square to the feed: no slide
    assert np.linalg.norm(rig._slip) == 0


def test_estop_and_lost_controller_heartbeat_close_every_valve() -> None:
    rig = _rig()
    rig.faults.estop = True
    _run(rig, [10000] * 8, 1.0)
    assert np.allclose(rig.q, 0) and not rig.hydraulics_on
    rig = _rig()
    rig.set_valves(np.full(8, 10000.0))
    rig.controller_alive(1, motion_enable=True)
    for _ in range(300):  # the controller alive counter never moves again
        rig.step(P.dt_s)
    assert not rig.valves_live()
    assert np.abs(rig.v[[0, 2, 3, 5]]).max() < 1e-6


def test_fault_switches() -> None:
    rig = _rig()
    s0 = rig.sensors()
    rig.faults.frozen_sensors = True
    rig.q[:] = 0.3
    assert np.array_equal(rig.sensors().q, s0.q)
    rig.faults.heartbeat_stopped = True
    a = rig.sensors().alive
    assert rig.sensors().alive == a
    rig = _rig()
    rig.faults.stuck_valves[0] = 8000.0
    _run(rig, [0] * 8, 1.0)
    assert rig.q[0] > 0.05


def test_no_motion_enable_locks_every_cylinder_a_stuck_valve_too() -> None:
    rig = _rig()
    rig.faults.stuck_valves[0] = 9000.0
    _run(rig, [0] * 8, 0.5)  # enabled: the stuck spool slews the boom
    v0 = rig.v[0]
    assert v0 > 0.1
    dt = P.dt_s
    for _ in range(round(5 * P.valves.lock_lag_s / dt)):
        rig.controller_alive(int(rig.t_s * 100) % 256, motion_enable=False)
        rig.step(dt)
    # the pilot pressure is gone: the load-holding valves stop the joint with lock_lag_s
    assert abs(rig.v[0]) < 0.01 * v0
    assert rig.r == 0.0


def test_the_simulator_reads_the_same_axes_from_the_dbc() -> None:
    """Its CAN node takes the axis signals from the DBC file, as the controller does."""
    import can

    from controller.can.codec import JOINT_POSITIONS, JOINT_VALVES
    from sim.canio import SimCanNode

    bus = can.Bus(interface="virtual", channel="sim-dbc-axes")
    try:
        node = SimCanNode(_rig(), bus)
        assert node.valves == JOINT_VALVES
        assert node.positions == JOINT_POSITIONS
    finally:
        bus.shutdown()


def test_the_true_rig_is_a_seeded_draw_off_the_drawing() -> None:
    """Each true-rig seed is its own machine, the same every time; its encoders read the true
    joints plus their zero errors; ``None`` is the drawing itself."""
    from sim.truth import RigErrors

    a = load_boom(P.deflection, true_rig=P.true_rig, true_rig_seed=1)
    b = load_boom(P.deflection, true_rig=P.true_rig, true_rig_seed=1)
    c = load_boom(P.deflection, true_rig=P.true_rig, true_rig_seed=2)
    assert isinstance(a.errors, RigErrors)
    assert np.array_equal(a.errors.screws, b.errors.screws)
    assert not np.array_equal(a.errors.screws, c.errors.screws)
    assert np.array_equal(BOOM.errors.screws, BOOM.screws) and not BOOM.errors.zero_offsets.any()
    tilt = np.arccos(np.clip(np.sum(a.errors.screws[:, :3] * a.screws[:, :3], axis=1), -1, 1))
    revolute = np.linalg.norm(a.screws[:, :3], axis=1) > 0
    assert np.all(tilt[revolute] < 6 * P.true_rig.axis_direction_sigma_rad)
    assert np.all(np.abs(a.errors.zero_offsets) < 6 * P.true_rig.zero_offset_sigma_rad)
    q = np.array([0.1, -0.2, 1.7, 0.05, 0.1, -0.1])
    r = a.readings(q)
    scale = np.eye(6)[2] * (a.errors.telescope_scale - 1) * q[2]  # grows with the extension
    assert np.allclose(r - q, a.errors.zero_offsets + scale)
    # where the controller's drawing puts the feeder front at these readings, the machine as
    # built does not: centimetres off
    front = np.array([4.0, 0.0, 0.0, 1.0])
    miss = np.linalg.norm((a.pose(q) @ front)[:3] - (BOOM.pose(r) @ front)[:3])
    assert 0.005 < miss < 0.2
