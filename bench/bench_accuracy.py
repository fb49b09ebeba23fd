"""Accuracy benchmark: the calibrated controller against the paper-faithful one, side by side
on the same simulated machines as built, seeds, faces and plans. One run; prints, asserts nothing.

    .venv/bin/python bench/bench_accuracy.py [--seeds 5] [--plan plans/traelen.json]
    .venv/bin/python bench/bench_accuracy.py --slides [--seeds 5]
    .venv/bin/python bench/bench_accuracy.py --floor [--seeds 5] [--plan plans/face-demo.json]

Per seed ``s``: the simulated machine as built with true-rig seed ``s`` (sim/truth.py), calibrated
in process by ``jumbo calibrate``'s procedure (24 poses, total station σ 1 mm); then the plan's
round on a smooth and on a rough face (round seed ``s``) with the rig file's drawing (the
paper-faithful baseline: nominal model, no compensation, no face scan; the controller's phases
as in the other mode) and with the calibrated rig file. Mean e
(the simulator's as-drilled truth) and the holes within their type's tolerance; the ratio is
baseline / calibrated, in this process. The calibrated rounds have the face scanned (``jumbo
round --face-scan``); the baseline has no scan. Beside mean e, the mean e across the planned axis
(what the boom's aim decides) and the rock's floor: the mean e a perfect boom would score, the
rock's standoff from the plan's face along each planned axis (0 on the smooth face). Then, for
seed 1, a table per error source, each switched on alone in the simulator, for both modes.

``--slides``: only the slides caught at contact (``controller/slide.py``). Per seed, the machine
as built and calibrated, the rough face, without and with the face scan: the controller as it is
(a front that slid beyond its limit collared again) against the same controller blind to slides
(``slide_travel_m`` 10 m), in this process; mean e, across the axis, within tolerance and the
holes collared again.

``--floor``: only the rock's floor on the rough face, per seed: a perfect boom's mean e and the
holes it puts within their type's tolerance (no rounds; a second or so).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from controller.calibration import calibrated_rig_text
from controller.plans import Plan, load_plan
from controller.plans.asdrilled import validate_as_drilled
from controller.report import build_report
from controller.rig_model import DEFAULT_RIG_PATH, RigModel, load_rig, parse_rig
from controller.tolerance import DEFAULT_TOLERANCES_M
from jumbo.calibrate import calibrate, survey_in_process
from jumbo.localround import LocalRound
from sim.face import build_face
from sim.params import SimParams, load_params


def run(
    rig: RigModel,
    plan: Plan,
    face: str,
    seed: int,
    true_rig: int | None,
    params: SimParams,
    scan: bool = False,
) -> tuple[float, int, int, float]:
    """Mean e (m), holes within tolerance, holes planned, mean e across the planned axis (m)."""
    with tempfile.TemporaryDirectory() as tmp:
        scan_file = Path(tmp) / "scan.ply" if scan else None
        lr = LocalRound(rig, plan, face, seed, params, true_rig_seed=true_rig, scan_file=scan_file)  # type: ignore[arg-type]
        try:
            res = lr.run()
        finally:
            lr.close()
    rep = build_report(plan, validate_as_drilled(res.as_drilled, "sim"))
    s = rep.summary
    return (
        float(s.mean_e or np.nan),
        s.within_tolerance,
        s.planned,
        float(s.mean_e_across or np.nan),
    )


def rock_floor(plan: Plan, face: str, seed: int, params: SimParams) -> tuple[float, int]:
    """A perfect boom on this face: its mean e, and how many holes it puts within their type's
    tolerance (the report's, ``DEFAULT_TOLERANCES_M``). Its e is the distance, along each
    planned hole's axis, from the planned collar to the simulator's rock (the face's relief; 0
    on the smooth face)."""
    collars, toes = plan.collars_m(), plan.toes_m()
    rock = build_face(collars, toes, face, params.face, seed)  # type: ignore[arg-type]
    out, within = [], 0
    for h, c, t in zip(plan.holes, collars, toes, strict=True):
        a = (t - c) / np.linalg.norm(t - c)
        hit = rock.hit(c - 0.5 * a, a)
        e = abs(hit[0] - 0.5) if hit else np.nan
        out.append(e)
        within += bool(e <= DEFAULT_TOLERANCES_M[h.type])
    return float(np.nanmean(out)), within


def calibrated(nominal: RigModel, plan: Plan, true_rig: int | None, seed: int) -> RigModel:
    cal = calibrate(nominal, survey_in_process(nominal, plan, "smooth", seed, true_rig))
    text = DEFAULT_RIG_PATH.read_text(encoding="utf-8")
    return parse_rig(calibrated_rig_text(text, nominal, cal, "bench"))


def slides(nominal: RigModel, plan: Plan, seeds: int, p: SimParams) -> None:
    """The ``--slides`` table (see the module's docstring)."""
    t0 = time.perf_counter()
    totals: dict[tuple[bool, str], list[tuple[float, int, int, float, int]]] = {}
    print("rough face, calibrated; mean e in cm (across), within tolerance, collared again")
    for s in range(1, seeds + 1):
        cal = calibrated(nominal, plan, s, s)
        blind = cal.model_copy(
            update={"control": cal.control.model_copy(update={"slide_travel_m": 10.0})}
        )
        line = []
        for scan in (False, True):
            for mode, rig in (("blind", blind), ("caught", cal)):
                with tempfile.TemporaryDirectory() as tmp:
                    lr = LocalRound(
                        rig, plan, "rough", s, p, true_rig_seed=s,
                        scan_file=Path(tmp) / "scan.ply" if scan else None,
                    )  # fmt: skip
                    try:
                        res = lr.run()
                    finally:
                        lr.close()
                summary = build_report(plan, validate_as_drilled(res.as_drilled, "sim")).summary
                again = sum(
                    e["kind"] == "hole_slid" and e["action"] == "recollar" for e in res.events
                )
                r = (
                    float(summary.mean_e or np.nan),
                    summary.within_tolerance,
                    summary.planned,
                    float(summary.mean_e_across or np.nan),
                    again,
                )
                key = "scan" if scan else "no scan"
                totals.setdefault((scan, mode), []).append(r)
                line.append(
                    f"{key} {mode} {r[0] * 100:.2f} ({r[3] * 100:.2f}) {r[1]}/{r[2]}, {r[4]} again"
                )
        print(f"  seed {s}: " + "; ".join(line), flush=True)
    print("over the seeds:")
    for scan in (False, True):
        b, c = totals[(scan, "blind")], totals[(scan, "caught")]
        planned = sum(r[2] for r in c)
        print(
            f"  {'scan' if scan else 'no scan':7s} blind to slides (baseline) mean e "
            f"{np.mean([r[0] for r in b]) * 100:.2f} cm (across "
            f"{np.mean([r[3] for r in b]) * 100:.2f}), within {sum(r[1] for r in b)}/{planned}; "
            f"slides caught {np.mean([r[0] for r in c]) * 100:.2f} cm (across "
            f"{np.mean([r[3] for r in c]) * 100:.2f}), within {sum(r[1] for r in c)}/{planned}, "
            f"{sum(r[4] for r in c)} collared again; across ratio "
            f"{np.mean([r[3] for r in b]) / np.mean([r[3] for r in c]):.2f}x"
        )
    print(f"({time.perf_counter() - t0:.0f} s)")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--plan", default="plans/traelen.json")
    ap.add_argument("--slides", action="store_true", help="only the slides caught at contact")
    ap.add_argument(
        "--floor", action="store_true", help="only the rock's floor on the rough face (no rounds)"
    )
    args = ap.parse_args()
    nominal = load_rig()
    plan = load_plan(args.plan)
    p = load_params()
    if args.slides:
        slides(nominal, plan, args.seeds, p)
        return 0
    if args.floor:
        per_seed = [rock_floor(plan, "rough", s, p) for s in range(1, args.seeds + 1)]
        for s, (e, n) in enumerate(per_seed, start=1):
            print(
                f"  seed {s}: a perfect boom, rough face: mean e {e * 100:.2f} cm, within {n}/{len(plan.holes)}"
            )
        n_all = sum(n for _, n in per_seed)
        print(
            f"{plan.name or args.plan}, rough face, seeds 1-{args.seeds}: a perfect boom scores mean e "
            f"{np.mean([e for e, _ in per_seed]) * 100:.2f} cm, within {n_all}/"
            f"{len(plan.holes) * args.seeds} ({100 * n_all / (len(plan.holes) * args.seeds):.0f} %)"
        )
        return 0
    t0 = time.perf_counter()
    rows: dict[tuple[str, str], list[tuple[float, int, int, float]]] = {}
    floors: dict[str, list[tuple[float, int]]] = {}
    print(
        f"{plan.name or args.plan}, {len(plan.holes)} holes; mean e in cm (across the planned"
        " axis), within tolerance; the rock's floor"
    )
    for s in range(1, args.seeds + 1):
        cal = calibrated(nominal, plan, s, s)
        line = [f"seed {s}:"]
        for face in ("smooth", "rough"):
            floors.setdefault(face, []).append(rock_floor(plan, face, s, p))
            for mode, rig in (("paper-faithful", nominal), ("calibrated+scan", cal)):
                r = run(rig, plan, face, s, s, p, scan=mode == "calibrated+scan")
                rows.setdefault((face, mode), []).append(r)
                line.append(f"{face} {mode} {r[0] * 100:.2f} ({r[3] * 100:.2f}) {r[1]}/{r[2]}")
            e_floor, in_floor = floors[face][-1]
            line.append(f"{face} floor {e_floor * 100:.2f} {in_floor}/{len(plan.holes)}")
        print("  " + "; ".join(line[1:]), f"[{line[0]}]", flush=True)
    print("over the seeds:")
    for face in ("smooth", "rough"):
        base = np.array([r[0] for r in rows[(face, "paper-faithful")]])
        new = np.array([r[0] for r in rows[(face, "calibrated+scan")]])
        within = sum(r[1] for r in rows[(face, "calibrated+scan")])
        planned = sum(r[2] for r in rows[(face, "calibrated+scan")])
        within_b = sum(r[1] for r in rows[(face, "paper-faithful")])
        across_b = np.mean([r[3] for r in rows[(face, "paper-faithful")]])
        across = np.mean([r[3] for r in rows[(face, "calibrated+scan")]])
        print(
            f"  {face:6s} paper-faithful (baseline) mean e {base.mean() * 100:5.2f} cm "
            f"(across {across_b * 100:.2f}), within {within_b}/{planned}; calibrated, face scanned "
            f"{new.mean() * 100:5.2f} cm (across {across * 100:.2f}), within {within}/{planned} "
            f"({100 * within / planned:.0f} %); ratio {base.mean() / new.mean():.1f}x; the rock's "
            f"floor {np.mean([f[0] for f in floors[face]]) * 100:.2f} cm, within "
            f"{sum(f[1] for f in floors[face])}/{planned}"
        )

    print(
        "\nerror sources, seed 1, each alone in the simulator (mean e, cm); the calibration is"
        " machine 1's with all its droop, so where a source is off it over-compensates:"
    )
    # the boom's yield under the feed force turns holes, it does not move collars: it is off
    # here with the droop, and measured on its own by bench/bench_feed_load.py
    off_droop = p.deflection.model_copy(
        update={
            "boom_rad_at_7m": 0.0,
            "feed_weight_rad": 0.0,
            "feeder_lift_rad": 0.0,
            "feed_force_kN": 0.0,
        }
    )
    no_droop = p.model_copy(update={"deflection": off_droop})
    no_slip = p.face.model_copy(update={"slip_gain_m": 0.0})
    cal1 = calibrated(nominal, plan, 1, 1)
    sources = (
        ("nothing (the drawing, no droop, smooth)", no_droop, None, "smooth"),
        ("as built (axes, encoder zeros, scale)", no_droop, 1, "smooth"),
        ("droop (boom and feed weight)", p, None, "smooth"),
        ("rough face, no slide", no_droop.model_copy(update={"face": no_slip}), None, "rough"),
        ("rough face with its slide", no_droop, None, "rough"),
        ("all of them", p, 1, "rough"),
    )
    for label, params, true_rig, face in sources:
        b = run(nominal, plan, face, 1, true_rig, params)[0]
        c = run(cal1, plan, face, 1, true_rig, params)[0]
        print(f"  {label:42s} paper-faithful {b * 100:5.2f}   calibrated {c * 100:5.2f}")
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
