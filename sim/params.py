"""The simulator's parameters (``sim/params.toml``), validated once."""

from __future__ import annotations

import tomllib
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

PARAMS_PATH = Path(__file__).with_name("params.toml")


class _M(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Valves(_M):
    deadband: float = Field(ge=0, lt=0.5)
    lag_s: float = Field(gt=0)
    velocity_scale: float = Field(gt=0)
    drift: tuple[float, float, float, float, float, float, float]
    mechanical_margin: float = Field(ge=0)
    lock_lag_s: float = Field(gt=0)


class Encoders(_M):
    resolution: float = Field(gt=0)
    noise_sigma: float = Field(ge=0)


class Deflection(_M):
    boom_rad_at_7m: float
    reference_length_m: float = Field(gt=0)
    feed_weight_rad: float = 0.0
    feeder_lift_rad: float = 0.0
    feed_force_kN: float = Field(default=0.0, ge=0)
    slew_compliance_rad_per_kNm: float = Field(default=0.0, ge=0)
    lift_compliance_rad_per_kNm: float = Field(default=0.0, ge=0)


class TrueRig(_M):
    """The machine's manufacturing and wear errors against its drawing (``sim/truth.py``)."""

    zero_offset_sigma_rad: float = Field(ge=0)
    zero_offset_sigma_m: float = Field(ge=0)
    axis_position_sigma_m: float = Field(ge=0)
    axis_direction_sigma_rad: float = Field(ge=0)
    telescope_scale_sigma: float = Field(ge=0)


class RockDrill(_M):
    air_speed_m_s: float = Field(gt=0)
    penetration_m_s: float = Field(gt=0)
    contact_pressure_bar: float = Field(gt=0)
    idle_pressure_bar: float = Field(ge=0)
    seat_give_m: tuple[float, float]


class Face(_M):
    margin_m: float = Field(gt=0)
    grid_m: float = Field(gt=0)
    rough_bumps_per_m2: float = Field(ge=0)
    rough_amplitude_m: float = Field(ge=0)
    rough_width_m: tuple[float, float]
    friction: float = Field(ge=0)
    slip_gain_m: float = Field(ge=0)
    slip_max_m: float = Field(ge=0)
    slip_reference_speed_m_s: float = Field(gt=0)


class Survey(_M):
    noise_sigma_m: float = Field(ge=0)
    scan_spacing_m: float = Field(gt=0)
    scan_noise_sigma_m: float = Field(ge=0)


class Safety(_M):
    controller_heartbeat_timeout_s: float = Field(gt=0)


class SimParams(_M):
    dt_s: float = Field(gt=0)
    valves: Valves
    encoders: Encoders
    deflection: Deflection
    true_rig: TrueRig
    rock_drill: RockDrill
    face: Face
    survey: Survey
    safety: Safety

    def in_rock(self, penetration_m_s: float) -> SimParams:
        """The same machine in another rock: the rock drill's penetration set (soft rock for
        demos, browser tests and the rounds whose test is not the drilling)."""
        drill = self.rock_drill.model_copy(update={"penetration_m_s": penetration_m_s})
        return self.model_copy(update={"rock_drill": drill})


def load_params(path: str | Path | None = None) -> SimParams:
    return SimParams.model_validate(
        tomllib.loads(Path(path or PARAMS_PATH).read_text(encoding="utf-8"))
    )
