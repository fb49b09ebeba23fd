"""Round benchmark: simulated-time speed, control-cycle jitter at 100 Hz, and accuracy on the
Trælen plan, with the simulator's error sources taken apart. One run; prints, asserts nothing.

    .venv/bin/python bench/bench_round.py [--quick]

- Speed: simulated seconds per wall second of a whole Flekkefjord round (controller and rig
  on one python-can virtual bus, every frame encoded and decoded).
- Jitter: 10 s paced at real time; the period between control cycles (p50, p99) and its
  deviation from 10 ms, against a named baseline: the same pacing loop doing no work.
- Accuracy: mean e of the Trælen round (simulator's as-drilled survey) on a smooth and a rough
  face, with the ramped approach and with an aggressive one (no creep), then the rough ramped
  round again with the droop off and with the slide off, to say what each contributes.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from controller.plans import Plan, load_plan
from controller.plans.asdrilled import validate_as_drilled
from controller.report import build_report
from controller.rig_model import RigModel, load_rig
from jumbo.localround import LocalRound
from sim.params import SimParams, load_params


def mean_e(
    rig: RigModel, plan: Plan, face: str, params: SimParams | None = None, seed: int = 1
) -> tuple[float, float]:
    lr = LocalRound(rig, plan, face, seed, params)  # type: ignore[arg-type]
    try:
        res = lr.run()
    finally:
        lr.close()
    assert res.status == "done", res.status
    rep = build_report(plan, validate_as_drilled(res.as_drilled, "sim"))
    return float(rep.summary.mean_e or 0.0), res.sim_time_s / res.wall_time_s


def paced_periods(step, seconds: float, dt: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Run ``step`` every ``dt`` of wall time (sleep until the next deadline); cycle start times."""
    n = round(seconds / dt)
    starts = np.empty(n)
    t0 = time.perf_counter()
    for k in range(n):
        deadline = t0 + k * dt
        while (now := time.perf_counter()) < deadline:
            if deadline - now > 0.002:
                time.sleep(deadline - now - 0.001)
        starts[k] = time.perf_counter()
        step()
    return np.diff(starts)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="skip the error-source runs")
    args = ap.parse_args()
    rig = load_rig()
    dt = 1.0 / rig.control.rate_hz
    fl = load_plan("plans/flekkefjord.json")
    tr = load_plan("plans/traelen.json")

    lr = LocalRound(rig, fl, "smooth", 1)
    res = lr.run()
    lr.close()
    per_cycle_us = np.median(res.cycle_wall_s) * 1e6
    print(
        f"speed: Flekkefjord round, {res.sim_time_s:.0f} s simulated in {res.wall_time_s:.1f} s wall: "
        f"x{res.sim_time_s / res.wall_time_s:.1f} real time; one cycle (rig step + controller tick, "
        f"8 CAN frames) median {per_cycle_us:.0f} µs = {per_cycle_us / (dt * 1e6) * 100:.1f} % of the 10 ms budget"
    )

    lr = LocalRound(rig, fl, "smooth", 1)
    lr.run_for(0.2)
    lr.start()
    loop = paced_periods(lr.step, 10.0, dt)
    lr.close()
    base = paced_periods(lambda: None, 10.0, dt)
    for name, p in (("baseline: empty paced loop", base), ("controller + simulated rig", loop)):
        dev = np.abs(p - dt) * 1e3
        print(
            f"jitter, {name:<28} period p50 {np.median(p) * 1e3:.3f} ms p99 {np.percentile(p, 99) * 1e3:.3f} ms; "
            f"|period − 10 ms| p50 {np.median(dev):.3f} ms p99 {np.percentile(dev, 99):.3f} ms"
        )
    print(
        f"jitter ratio (p99 deviation, loop / baseline): {np.percentile(np.abs(loop - dt), 99) / max(np.percentile(np.abs(base - dt), 99), 1e-9):.1f}x"
    )

    fast = rig.model_copy(
        update={
            "control": rig.control.model_copy(
                update={"approach_slow_m_s": rig.control.approach_fast_m_s}
            )
        }
    )
    print(
        "\naccuracy, Trælen plan (paper, field: Flekkefjord 4.6 cm smooth, Trælen 19.1 cm rough):"
    )
    for label, r in (("ramped approach", rig), ("aggressive approach", fast)):
        for face in ("smooth", "rough"):
            e, speed = mean_e(r, tr, face)
            print(
                f"  {face:<6} face, {label:<19} mean e {e * 100:5.1f} cm   (x{speed:.0f} real time)"
            )
    if not args.quick:
        p = load_params()
        no_droop = p.model_copy(
            update={"deflection": p.deflection.model_copy(update={"boom_rad_at_7m": 0.0})}
        )
        no_slip = p.model_copy(update={"face": p.face.model_copy(update={"slip_gain_m": 0.0})})
        neither = no_droop.model_copy(update={"face": no_slip.face})
        print("\nerror sources, rough face, ramped approach:")
        for label, params in (
            ("all", p),
            ("no droop", no_droop),
            ("no slide", no_slip),
            ("neither (face relief + tracking)", neither),
        ):
            e, _ = mean_e(rig, tr, "rough", params)
            print(f"  {label:<34} mean e {e * 100:5.1f} cm")
        e, _ = mean_e(rig, tr, "smooth", neither)
        print(f"  {'smooth face, neither (tracking only)':<34} mean e {e * 100:5.1f} cm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
