"""PID with velocity feed-forward on one hydraulic valve (paper eq. 17–18).

    e(t) = θ_d(t) − θ_c(t)                                                  (18)
    u(t) = k_p e + k_i ∫ e dt + k_d de/dt + k_ff θ̇_d,   clamped to ±u_max    (17)

``u`` is in valve units (±10000 = ±100 %). Anti-windup by conditional integration: the integral
is not advanced while the output is saturated and the error would drive it further into
saturation, and ``|k_i ∫e|`` is clamped to ``u_max``. The derivative is of the error, taken by a
backward difference (0 on the first update).

Edge cases, each tested:
- ``dt == 0``: returns the last output and changes nothing (a repeated sample).
- ``dt < 0``: :class:`ValueError` (time went backwards: a caller bug, never silently absorbed).
- any NaN or infinite input: returns 0 (valve closed), leaves the state untouched and sets
  :attr:`PID.fault`, so the caller can stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from controller.rig_model import PIDGains

VALVE_MAX = 10000.0


@dataclass
class PID:
    gains: PIDGains
    u_max: float = VALVE_MAX
    integral: float = 0.0
    last_error: float | None = None
    last_output: float = 0.0
    fault: str | None = field(default=None)

    def reset(self) -> None:
        self.integral = 0.0
        self.last_error = None
        self.last_output = 0.0
        self.fault = None

    def update(self, theta_d: float, theta_dot_d: float, theta_c: float, dt_s: float) -> float:
        if dt_s < 0:
            raise ValueError(f"PID.update: negative dt_s {dt_s}")
        if not all(math.isfinite(v) for v in (theta_d, theta_dot_d, theta_c, dt_s)):
            self.fault = "non-finite PID input"
            return 0.0
        if dt_s == 0:
            return self.last_output
        g = self.gains
        e = theta_d - theta_c
        de = 0.0 if self.last_error is None else (e - self.last_error) / dt_s
        unsat = g.kp * e + g.ki * self.integral + g.kd * de + g.kff * theta_dot_d
        saturated_same_way = abs(unsat) >= self.u_max and unsat * e > 0
        if not saturated_same_way and g.ki > 0:
            self.integral += e * dt_s
            limit = self.u_max / g.ki
            self.integral = max(-limit, min(limit, self.integral))
        u = g.kp * e + g.ki * self.integral + g.kd * de + g.kff * theta_dot_d
        u = max(-self.u_max, min(self.u_max, u))
        self.last_error = e
        self.last_output = u
        return u


def with_deadband(u: float, deadband: float, u_max: float = VALVE_MAX) -> int:
    """Valve command with deadband compensation: ``sign(u) (d + |u|/u_max (1 − d)) u_max``.

    A compensated proportional valve passes no flow below ``deadband`` of its stroke; the offset
    makes the PID's output act linearly. Below 0.5 valve units the valve stays closed.
    """
    if abs(u) < 0.5:
        return 0
    mag = deadband * u_max + min(abs(u), u_max) * (1.0 - deadband)
    return round(math.copysign(min(mag, u_max), u))
