"""The feed's turn under the feed force: the calibrated rig file aimed for it, against the same
file without it (``feed_tilt`` zeroed), side by side on the same machine as built, face and seed.
One run; prints, asserts nothing.

    .venv/bin/python bench/bench_feed_load.py [--seeds 3]

Per seed: the machine as built (true rig = seed) is calibrated in process (the designed poses,
then the feed pressed at poses like the round's), and the Trælen round is drilled on a smooth
and a rough face. Printed: the mean angle between planned and drilled hole axes (mrad, the
simulator's truth), its ratio against the baseline (the file without its feed turn), and mean e
(the collar: the turn does not move it, the front is held on the rock).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from controller.calibration import calibrated_rig_text, identify
from controller.plans import load_plan
from controller.plans.asdrilled import validate_as_drilled
from controller.report import build_report
from controller.rig_model import DEFAULT_RIG_PATH, RigModel, load_rig, parse_rig
from jumbo.calibrate import survey_in_process
from jumbo.localround import LocalRound


def one(rig: RigModel, face: str, seed: int) -> tuple[float, float]:
    """Mean angle deviation (rad) and mean e (m) of the Trælen round."""
    plan = load_plan("plans/traelen.json")
    lr = LocalRound(rig, plan, face, seed, true_rig_seed=seed)
    try:
        res = lr.run()
    finally:
        lr.close()
    rep = build_report(plan, validate_as_drilled(res.as_drilled, "sim"))
    angles = [h.angle_deviation_deg for h in rep.holes if h.angle_deviation_deg is not None]
    return float(np.radians(np.mean(angles))), float(rep.summary.mean_e or np.nan)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    drawing = load_rig()
    plan = load_plan("plans/traelen.json")
    rows: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for seed in range(1, args.seeds + 1):
        t0 = time.perf_counter()
        survey = survey_in_process(drawing, plan, "smooth", seed=seed, true_rig_seed=seed)
        cal = identify(drawing, survey.poses, survey.targets_on_feed_m, survey.sigma_m)
        text = calibrated_rig_text(DEFAULT_RIG_PATH.read_text(encoding="utf-8"), drawing, cal, "")
        turned = parse_rig(text)
        assert turned.calibration is not None
        unturned = turned.model_copy(
            update={"calibration": turned.calibration.model_copy(update={"feed_tilt": (0.0,) * 4})}
        )
        tilt = cal.feed_tilt
        print(
            f"seed {seed}: calibrated, {tilt.poses if tilt else 0} poses loaded, the turn's fit "
            f"rms {tilt.residual_rms_rad * 1000 if tilt else float('nan'):.2f} mrad"
        )
        for face in ("smooth", "rough"):
            for name, rig in (("baseline (no turn)", unturned), ("aimed for the turn", turned)):
                a, e = one(rig, face, seed)
                rows.setdefault((face, name), []).append((a, e))
                print(f"  {face:6s} {name:18s} angle {a * 1000:5.2f} mrad, mean e {e * 100:.2f} cm")
        print(f"  ({time.perf_counter() - t0:.0f} s wall)")
    for face in ("smooth", "rough"):
        base = np.array(rows[(face, "baseline (no turn)")])
        new = np.array(rows[(face, "aimed for the turn")])
        print(
            f"{face}, over {args.seeds} seeds: angle {base[:, 0].mean() * 1000:.2f} -> "
            f"{new[:, 0].mean() * 1000:.2f} mrad (ratio {new[:, 0].mean() / base[:, 0].mean():.2f} "
            f"against the baseline); mean e {base[:, 1].mean() * 100:.2f} -> "
            f"{new[:, 1].mean() * 100:.2f} cm"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
