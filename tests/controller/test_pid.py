"""PID with feed-forward (eq. 17): the law, the clamp, anti-windup, and dt = 0, dt < 0, NaN."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.pid import PID, with_deadband
from controller.rig_model import PIDGains

G = PIDGains(kp=1000.0, ki=200.0, kd=50.0, kff=4000.0)


def test_first_update_is_eq_17() -> None:
    pid = PID(G)
    u = pid.update(theta_d=0.2, theta_dot_d=0.1, theta_c=0.15, dt_s=0.01)
    e = 0.05
    assert u == pytest.approx(G.kp * e + G.ki * e * 0.01 + 0.0 + G.kff * 0.1)


def test_derivative_of_the_error() -> None:
    pid = PID(PIDGains(kp=0, ki=0, kd=10.0, kff=0))
    pid.update(0.0, 0.0, 0.0, 0.01)
    assert pid.update(0.0, 0.0, -0.001, 0.01) == pytest.approx(10.0 * 0.001 / 0.01)


@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10), st.floats(1e-4, 1.0))
def test_output_is_always_clamped(td: float, tdd: float, tc: float, dt: float) -> None:
    pid = PID(G)
    for _ in range(5):
        u = pid.update(td, tdd, tc, dt)
        assert -10000 <= u <= 10000


def test_anti_windup_integral_stops_growing_in_saturation() -> None:
    pid = PID(G)
    for _ in range(1000):
        pid.update(100.0, 0.0, 0.0, 0.01)  # e = 100: far into saturation
    assert pid.last_output == 10000
    assert pid.integral == pytest.approx(
        0.0
    )  # never advanced: the output was saturated the same way
    # Leaving saturation, the controller responds at once instead of unwinding a huge integral.
    assert pid.update(0.0, 0.0, 0.001, 0.01) < 0


def test_integral_is_clamped_even_below_saturation() -> None:
    pid = PID(PIDGains(kp=0.0, ki=1.0, kd=0.0, kff=0.0))
    for _ in range(100):
        pid.update(1000.0, 0.0, 0.0, 1.0)
    assert abs(pid.integral * 1.0) <= 10000


def test_dt_zero_returns_the_last_output_and_changes_nothing() -> None:
    pid = PID(G)
    u = pid.update(0.1, 0.0, 0.0, 0.01)
    state = (pid.integral, pid.last_error)
    assert pid.update(5.0, 5.0, -5.0, 0.0) == u
    assert (pid.integral, pid.last_error) == state


def test_negative_dt_raises() -> None:
    with pytest.raises(ValueError, match="negative dt_s"):
        PID(G).update(0.1, 0.0, 0.0, -0.01)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_closes_the_valve_and_flags(bad: float) -> None:
    pid = PID(G)
    pid.update(0.1, 0.0, 0.0, 0.01)
    state = (pid.integral, pid.last_error)
    assert pid.update(0.1, 0.0, bad, 0.01) == 0.0
    assert pid.fault == "non-finite PID input"
    assert (pid.integral, pid.last_error) == state


def test_deadband_compensation() -> None:
    assert with_deadband(0.0, 0.05) == 0
    assert with_deadband(0.4, 0.05) == 0
    assert with_deadband(1.0, 0.05) == 501
    assert with_deadband(-10000.0, 0.05) == -10000
    assert with_deadband(5000.0, 0.05) == 5250
    assert with_deadband(20000.0, 0.05) == 10000
