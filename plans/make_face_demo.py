"""Make ``face-demo.{json,csv,xml}`` and ``face-demo-survey.json``: see plans/README.md.

    .venv/bin/python plans/make_face_demo.py

Deterministic (seeded); it refuses to write a plan the default ZETA X could not drill from the
set-up it describes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from controller.plans import Plan, dump_plan
from controller.plans.model import validate_plan_data
from controller.reach import check_holes
from controller.registration import transform_points
from controller.rig_model import load_rig

HERE = Path(__file__).resolve().parent
SEED = 20261212

# Section: 6.0 m wide, 3.5 m walls, arch of radius 3.4 m: crown 5.3 m above the floor.
HALF_WIDTH, WALL_H, ARCH_R = 3.0, 3.5, 3.4
ARCH_ZC = WALL_H - math.sqrt(ARCH_R**2 - HALF_WIDTH**2)
ADVANCE = 4.5  # m: hole length of charged holes
LOOKOUT = math.radians(3.0)  # contour and lifter holes point 3° out of the section
CUT_CENTRE = (0.3, 1.6)  # (s, h): right of the centre line, above the lifters

# The set-up: in the rig frame the face is 10.9 m ahead, the tunnel's centre line runs 0.7 m to
# the rig's left, and the rig stands yawed 1.5° to the tunnel axis, on the floor.
FACE_X_RIG, CENTRE_Y_RIG, YAW_RIG = 10.9, 0.7, math.radians(1.5)
# In the site's plan frame (x east, y north, z up): the face centre on the floor, the heading.
FACE_PLAN = np.array([2450.000, 6130.000, 112.500])
HEADING = math.radians(35.0)


def frame(origin: np.ndarray, along: np.ndarray) -> np.ndarray:
    """Face frame F: x into the rock along ``along`` (horizontal), y to the left, z up."""
    a = along / np.linalg.norm(along)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = a, np.cross([0.0, 0.0, 1.0], a), [0.0, 0.0, 1.0]
    T[:3, 3] = origin
    return T


def outline_h(s: float) -> float:
    """Height of the section's outline above the floor at offset ``s`` (``|s| ≤ HALF_WIDTH``)."""
    return ARCH_ZC + math.sqrt(ARCH_R**2 - s * s)


def holes_in_face_frame() -> list[dict]:
    """Holes as (id, type, collar, direction, length, diameter) in F (x along the tunnel)."""
    out: list[dict] = []

    def add(
        kind: str, s: float, h: float, d: tuple[float, float, float], length: float, dia: float
    ) -> None:
        n = np.array(d) / np.linalg.norm(d)
        out.append(
            {"type": kind, "collar": np.array([0.0, s, h]), "dir": n, "length": length, "dia": dia}
        )

    # Cut: two 102 mm relief holes and three squares of cut holes around them, all parallel.
    cs, ch = CUT_CENTRE
    for ds in (-0.08, 0.08):
        add("relief", cs + ds, ch, (1, 0, 0), ADVANCE + 0.2, 102.0)
    for r, rot in ((0.18, 0.0), (0.35, math.pi / 4), (0.65, 0.0)):
        for k in range(4):
            ang = rot + k * math.pi / 2 + math.pi / 4
            add(
                "cut",
                cs + r * math.cos(ang),
                ch + r * math.sin(ang),
                (1, 0, 0),
                ADVANCE + 0.2,
                48.0,
            )
    # Contour: 0.15 m inside the outline, every ~0.6 m, pointing 3° outward (look-out).
    inset = 0.15
    pts = []
    for h in np.arange(0.7, WALL_H, 0.6):  # both walls
        pts += [
            (-HALF_WIDTH + inset, h, (0.0, -1.0, 0.0)),
            (HALF_WIDTH - inset, h, (0.0, 1.0, 0.0)),
        ]
    phi0 = math.atan2(WALL_H - ARCH_ZC, HALF_WIDTH)
    n_arch = int((math.pi - 2 * phi0) * ARCH_R / 0.6)
    for phi in np.linspace(phi0, math.pi - phi0, n_arch + 1):
        pts.append(
            (
                (ARCH_R - inset) * math.cos(phi),
                ARCH_ZC + (ARCH_R - inset) * math.sin(phi),
                (0.0, math.cos(phi), math.sin(phi)),
            )
        )
    for s, h, normal in pts:
        add(
            "contour",
            s,
            h,
            (math.cos(LOOKOUT), normal[1] * math.sin(LOOKOUT), normal[2] * math.sin(LOOKOUT)),
            ADVANCE,
            48.0,
        )
    # Lifters: along the floor, 0.25 m up, pointing 3° down; the corners also 3° out.
    for s in np.linspace(-HALF_WIDTH + 0.2, HALF_WIDTH - 0.2, 9):
        side = math.copysign(math.sin(LOOKOUT), s) if abs(s) > HALF_WIDTH - 0.5 else 0.0
        add("lifter", s, 0.25, (math.cos(LOOKOUT), side, -math.sin(LOOKOUT)), ADVANCE, 48.0)
    # Stoping: a 0.8 m grid, clear of the contour (0.55 m), the lifters (0.5 m) and the cut (0.95 m).
    for h in np.arange(0.85, 5.0, 0.8):
        for s in np.arange(-2.4, 2.41, 0.8):
            if h > outline_h(s) - 0.55 or abs(s) > HALF_WIDTH - 0.55:
                continue
            if math.hypot(s - cs, h - ch) < 0.95:
                continue
            add("stoping", s, h, (1, 0, 0), ADVANCE, 48.0)
    return out


def main() -> None:
    rig = load_rig()
    rng = np.random.default_rng(SEED)
    T_rig_F = frame(
        np.array([FACE_X_RIG, CENTRE_Y_RIG, 0.0]),
        np.array([math.cos(-YAW_RIG), math.sin(-YAW_RIG), 0.0]),
    )
    T_plan_F = frame(FACE_PLAN, np.array([math.cos(HEADING), math.sin(HEADING), 0.0]))
    T_plan_rig = T_plan_F @ np.linalg.inv(T_rig_F)

    holes = holes_in_face_frame()
    order = {"cut": 0, "relief": 1, "stoping": 2, "lifter": 3, "contour": 4}
    holes.sort(key=lambda h: (order[h["type"]], -h["collar"][2], -h["collar"][1]))
    doc_holes = []
    for i, h in enumerate(holes, start=1):
        collar_F = h["collar"]
        toe_F = collar_F + h["length"] * h["dir"]
        collar, toe = transform_points(T_plan_F, np.array([collar_F, toe_F]))
        doc_holes.append(
            {
                "id": str(i),
                "name": f"{h['type'][0].upper()}{i}",
                "type": h["type"],
                "collar": [round(float(c), 4) for c in collar],
                "toe": [round(float(c), 4) for c in toe],
                "diameter_mm": h["dia"],
            }
        )
    plan: Plan = validate_plan_data(
        {
            "name": "Face demo: 6.0 × 5.3 m drift, one ZETA X set-up (site coordinates)",
            "frame": "plan",
            "holes": doc_holes,
        },
        "face-demo",
    )

    # Reachability from the set-up, with the exact transform.
    T_rig_plan = np.linalg.inv(T_plan_rig)
    verdicts = check_holes(
        rig,
        [h.id for h in plan.holes],
        transform_points(T_rig_plan, plan.collars_m()),
        transform_points(T_rig_plan, plan.toes_m()),
    )
    bad = [f"{v.id}: {v.reason}" for v in verdicts if not v.reachable]
    if bad:
        raise SystemExit("face-demo not drillable from the set-up:\n" + "\n".join(bad))

    # The scan: a scanner behind the rig, its own frame yawed 57° and 1.6 m up, σ = 2 mm noise.
    T_scan_rig = frame(
        np.array([-9.0, 2.5, -1.6]),
        np.array([math.cos(math.radians(57)), math.sin(math.radians(57)), 0.0]),
    )
    T_scan_rig = np.linalg.inv(T_scan_rig)
    T_scan_plan = T_scan_rig @ T_rig_plan
    sigma = 0.002
    rig_targets = []
    for t in rig.targets:
        scan = transform_points(T_scan_rig, np.array([t.position_m]))[0] + rng.normal(0, sigma, 3)
        rig_targets.append({"name": t.name, "scan": [round(float(c), 4) for c in scan]})
    face_targets = []
    for name, (back, s, h) in {
        "F1": (-1.0, 2.95, 1.2),
        "F2": (-1.5, 2.95, 3.0),
        "F3": (-1.2, -2.95, 1.0),
        "F4": (-0.8, -2.95, 2.8),
    }.items():
        plan_pt = transform_points(T_plan_F, np.array([[back, s, h]]))[0]
        scan = transform_points(T_scan_plan, plan_pt[None])[0] + rng.normal(0, sigma, 3)
        face_targets.append(
            {
                "name": name,
                "plan": [round(float(c), 4) for c in plan_pt],
                "scan": [round(float(c), 4) for c in scan],
            }
        )
    survey = {
        "version": 1,
        "name": "Face demo set-up: scanner behind the rig, 3 rig targets, 4 wall control points",
        "sigma_m": 0.003,
        "rig_targets": rig_targets,
        "face_targets": face_targets,
    }

    (HERE / "face-demo.json").write_text(dump_plan(plan, "json"), encoding="utf-8")
    (HERE / "face-demo.csv").write_text(dump_plan(plan, "csv"), encoding="utf-8")
    (HERE / "face-demo.xml").write_text(dump_plan(plan, "iredes"), encoding="utf-8")
    (HERE / "face-demo-survey.json").write_text(
        json.dumps(survey, indent=2) + "\n", encoding="utf-8"
    )
    kinds = {k: sum(h.type.value == k for h in plan.holes) for k in order}
    print(
        f"{len(plan.holes)} holes {kinds}; all reachable; T_plan_rig origin {T_plan_rig[:3, 3].round(3)}"
    )


if __name__ == "__main__":
    main()
