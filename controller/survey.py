"""The three-target survey (paper section 6) and the registration ``T_rig_plan`` it gives.

A survey file (JSON) lists what the scanner measured, in the scanner's frame:

    {"version": 1, "name": "...", "sigma_m": 0.003,
     "rig_targets":  [{"name": "R1", "scan": [x, y, z]}, ...],
     "face_targets": [{"name": "F1", "scan": [x, y, z], "plan": [x, y, z]}, ...]}

``rig_targets`` are on the chassis: their rig-frame positions come from the rig file by name (or
an explicit ``"rig": [x, y, z]``). ``face_targets`` are points with known plan coordinates (survey
control on the face or walls) measured in the same scan; without them the scanner's frame is the
plan's frame. Each target may carry its own ``sigma_m`` (the scanner's 1σ for it).

    T_rig_plan = T_rig_scan · T_scan_plan     (T_scan_plan = I without face targets)

Refused with every reason at once (:class:`SurveyError`): fewer than three targets in a set,
repeated names, names the rig does not know, two targets within 5 cm (one target measured twice),
targets nearly on one line (their RMS distance from the best-fit line below 0.10 m, in either
frame; the rotation about that line would be undetermined), and an RMS residual above the
tolerance. The default tolerance is 10 mm: a terrestrial laser scanner of the VZ-400i class
measures a target centre to a few millimetres, so an RMS over 10 mm means a target was misread,
swapped or has moved, not noise. It is configurable per survey (``rms_tolerance_m``, at most
5 cm: :data:`MAX_RMS_TOLERANCE_M`) and per call.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from controller.errors import Problem, SurveyError
from controller.plans.jsonfmt import decode_json
from controller.plans.model import Plan, Version
from controller.registration import RigidFit, fit_rigid, line_spread_m, transform_points
from controller.rig_model import RigModel

DEFAULT_RMS_TOLERANCE_M = 0.010
DEFAULT_SIGMA_M = 0.003
MIN_SEPARATION_M = 0.05
MIN_LINE_SPREAD_M = 0.10
MAX_SURVEY_BYTES = 1024 * 1024

Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Point3 = tuple[Finite, Finite, Finite]
MIN_SIGMA_M = 1e-6
"""No scanner measures a target's centre better than a micrometre; below 1e-160 m the fit's
weights 1/σ² overflow (the SVD then fails: a review's 500)."""
MAX_RMS_TOLERANCE_M = 0.05
"""A survey may loosen its RMS tolerance to 5 cm at most, the cut's and the relief's collar
tolerance: beyond it the registration alone would misplace the holes, and the checklist that
shows it would pass a survey with two targets swapped (a review's 1.88 m RMS, passed with a
tolerance of 1e9 m)."""
Sigma = Annotated[float, Field(strict=True, ge=MIN_SIGMA_M, lt=1.0, allow_inf_nan=False)]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class RigTargetMeasurement(_Frozen):
    name: str = Field(min_length=1, max_length=64)
    scan: Point3
    rig: Point3 | None = None
    sigma_m: Sigma | None = None


class FaceTargetMeasurement(_Frozen):
    name: str = Field(min_length=1, max_length=64)
    scan: Point3
    plan: Point3
    sigma_m: Sigma | None = None


class Survey(_Frozen):
    version: Version = 1
    name: str = Field(default="", max_length=200)
    sigma_m: Sigma = DEFAULT_SIGMA_M
    rms_tolerance_m: (
        Annotated[float, Field(strict=True, gt=0, le=MAX_RMS_TOLERANCE_M, allow_inf_nan=False)]
        | None
    ) = None
    rig_targets: tuple[RigTargetMeasurement, ...] = Field(max_length=100)
    face_targets: tuple[FaceTargetMeasurement, ...] = Field(default=(), max_length=100)


@dataclass(frozen=True)
class TargetResidual:
    name: str
    stage: Literal["rig", "face"]
    residual_m: tuple[float, float, float]
    """Fitted minus measured, in the stage's output frame (rig or scanner), metres."""
    error_m: float


@dataclass(frozen=True)
class Registration:
    """``T_rig_plan`` (maps plan-frame points into the rig frame) and how far to trust it."""

    T_rig_plan: np.ndarray
    rms_m: float
    """RMS of every target residual, both stages together."""
    rms_tolerance_m: float
    targets: tuple[TargetResidual, ...]
    warnings: tuple[str, ...]
    rig_fit: RigidFit = field(repr=False)
    face_fit: RigidFit | None = field(repr=False)

    def to_rig(self, points_plan: np.ndarray) -> np.ndarray:
        return transform_points(self.T_rig_plan, points_plan)

    def point_sigma_m(self, points_plan: np.ndarray) -> np.ndarray:
        """1σ position error (m, ``√trace Cov``) that registration alone causes at each point."""
        p = np.asarray(points_plan, dtype=np.float64).reshape(-1, 3)
        if self.face_fit is None:
            cov = self.rig_fit.point_covariance(self.to_rig(p))
        else:
            in_scan = transform_points(self.face_fit.T, p)
            R = self.rig_fit.T[:3, :3]
            cov = R @ self.face_fit.point_covariance(in_scan) @ R.T
            cov = cov + self.rig_fit.point_covariance(transform_points(self.rig_fit.T, in_scan))
        return np.sqrt(np.trace(cov, axis1=1, axis2=2))

    def to_json(self) -> dict[str, Any]:
        return {
            "T_rig_plan": self.T_rig_plan.tolist(),
            "rms_m": self.rms_m,
            "rms_tolerance_m": self.rms_tolerance_m,
            "targets": [t.__dict__ | {"residual_m": list(t.residual_m)} for t in self.targets],
            "warnings": list(self.warnings),
        }


def parse_survey(raw: bytes | str, source: str = "<survey>") -> Survey:
    doc = decode_json(raw, source, MAX_SURVEY_BYTES, SurveyError)
    try:
        return Survey.model_validate(doc)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            loc = [str(p) for p in err["loc"]]
            target = None
            if len(err["loc"]) >= 2 and isinstance(err["loc"][1], int) and isinstance(doc, dict):
                items = doc.get(str(err["loc"][0]))
                item = (
                    items[err["loc"][1]]
                    if isinstance(items, list) and err["loc"][1] < len(items)
                    else None
                )
                if isinstance(item, dict) and isinstance(item.get("name"), str):
                    target = f"{err['loc'][0]}[{err['loc'][1]}] ({item['name']})"
            where = ".".join(loc[2:]) if target else ".".join(loc)
            msg = "unknown field" if err["type"] == "extra_forbidden" else err["msg"]
            problems.append(
                Problem(
                    None,
                    f"{target}.{where}" if target and where else target or where or "(document)",
                    msg,
                )
            )
        raise SurveyError(source, problems) from None


def load_survey(path: str | Path) -> Survey:
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SurveyError(
            str(p), [Problem(None, "(file)", f"cannot read: {exc.strerror}")]
        ) from None
    return parse_survey(raw, str(p))


def _geometry_problems(
    stage: str, names: list[str], frames: dict[str, np.ndarray]
) -> list[Problem]:
    out = []
    if len(names) < 3:
        out.append(
            Problem(
                None,
                stage,
                f"{len(names)} target(s); at least 3 needed to fix position and orientation",
            )
        )
        return out
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        out.append(Problem(None, stage, f"repeated target name(s): {', '.join(dup)}"))
    for frame, pts in frames.items():
        for i, j in combinations(range(len(names)), 2):
            d = float(np.linalg.norm(pts[i] - pts[j]))
            if d < MIN_SEPARATION_M:
                out.append(
                    Problem(
                        None,
                        stage,
                        f"targets {names[i]} and {names[j]} are {d:.3f} m apart in the {frame} coordinates: the same target twice? at least {MIN_SEPARATION_M} m expected",
                    )
                )
        spread = line_spread_m(pts)
        if spread < MIN_LINE_SPREAD_M:
            out.append(
                Problem(
                    None,
                    stage,
                    f"targets {', '.join(names)} are nearly collinear: RMS distance from their best-fit line {spread:.3f} m in the {frame} coordinates; at least {MIN_LINE_SPREAD_M:.3f} m needed",
                )
            )
    return out


def _residuals(
    stage: Literal["rig", "face"], names: list[str], fit: RigidFit
) -> list[TargetResidual]:
    return [
        TargetResidual(n, stage, (float(r[0]), float(r[1]), float(r[2])), float(np.linalg.norm(r)))
        for n, r in zip(names, fit.residuals, strict=True)
    ]


def register(
    survey: Survey, rig: RigModel, source: str = "<survey>", rms_tolerance_m: float | None = None
) -> Registration:
    """Fit ``T_rig_plan`` from the survey, or raise :class:`SurveyError` with every reason."""
    tol = rms_tolerance_m or survey.rms_tolerance_m or DEFAULT_RMS_TOLERANCE_M
    known = {t.name: t.position_m for t in rig.targets}
    problems: list[Problem] = []
    rig_names = [t.name for t in survey.rig_targets]
    rig_pts = []
    for t in survey.rig_targets:
        pos = t.rig or known.get(t.name)
        if pos is None:
            problems.append(
                Problem(
                    None,
                    "rig_targets",
                    f'target {t.name!r} matches no target of rig {rig.name} (known: {", ".join(known) or "none"}); give its rig coordinates as "rig"',
                )
            )
            pos = (np.nan, np.nan, np.nan)
        rig_pts.append(pos)
    scan_r = np.array([t.scan for t in survey.rig_targets], dtype=np.float64).reshape(-1, 3)
    rig_r = np.array(rig_pts, dtype=np.float64).reshape(-1, 3)
    if not problems:
        problems += _geometry_problems("rig_targets", rig_names, {"scanner": scan_r, "rig": rig_r})
    face = survey.face_targets
    face_names = [t.name for t in face]
    scan_f = np.array([t.scan for t in face], dtype=np.float64).reshape(-1, 3)
    plan_f = np.array([t.plan for t in face], dtype=np.float64).reshape(-1, 3)
    if face:
        problems += _geometry_problems(
            "face_targets", face_names, {"scanner": scan_f, "plan": plan_f}
        )
    if problems:
        raise SurveyError(source, problems)

    sig_r = np.array([t.sigma_m or survey.sigma_m for t in survey.rig_targets])
    rig_fit = fit_rigid(scan_r, rig_r, sig_r)
    residuals = _residuals("rig", rig_names, rig_fit)
    face_fit = None
    T = rig_fit.T
    if face:
        face_fit = fit_rigid(plan_f, scan_f, np.array([t.sigma_m or survey.sigma_m for t in face]))
        residuals += _residuals("face", face_names, face_fit)
        T = rig_fit.T @ face_fit.T
    rms = float(np.sqrt(np.mean([r.error_m**2 for r in residuals])))
    if rms > tol:
        worst = max(residuals, key=lambda r: r.error_m)
        raise SurveyError(
            source,
            [
                Problem(
                    None,
                    "residuals",
                    f"RMS residual {rms:.4f} m exceeds the tolerance {tol:.4f} m: a target misread, swapped or moved? largest: {worst.name} ({worst.stage}) {worst.error_m:.4f} m",
                )
            ],
        )
    warnings = []
    for stage, n in (("rig", len(rig_names)), ("face", len(face_names))):
        if n == 3:
            warnings.append(
                f"only 3 {stage} targets: their residuals cannot reveal one bad target; 4 or more can"
            )
    if rms > tol / 2:
        warnings.append(f"RMS residual {rms:.4f} m is more than half the tolerance {tol:.4f} m")
    return Registration(
        T_rig_plan=T,
        rms_m=rms,
        rms_tolerance_m=tol,
        targets=tuple(residuals),
        warnings=tuple(warnings),
        rig_fit=rig_fit,
        face_fit=face_fit,
    )


def plan_to_rig(plan: Plan, registration: Registration) -> Plan:
    """The plan's holes mapped into the rig frame by ``T_rig_plan`` (a plan already in it is returned)."""
    if plan.frame == "rig":
        return plan
    collars = registration.to_rig(plan.collars_m())
    toes = registration.to_rig(plan.toes_m())
    holes = tuple(
        h.model_copy(update={"collar": tuple(c.tolist()), "toe": tuple(t.tolist())})
        for h, c, t in zip(plan.holes, collars, toes, strict=True)
    )
    return plan.model_copy(update={"frame": "rig", "holes": holes})
