"""The ``jumbo`` command: every package's commands, and those that compose them.

    jumbo round PLAN [--survey S] [--face smooth|rough] [--speed N] [--seed N]
                [--report FILE] [--as-drilled FILE] [--json]          a round on the simulated rig
                [--in-process [--inject KIND[:ARGS]@PHASE[:HOLE]]]    … in one process, one fault
    jumbo faults [--json] [--plan P] [--only SPEC ...]              the fault matrix, simulated time
    jumbo up [--data DIR] [--port N] [--rigs r1,r2] [--face-plan P]   the whole system, simulated rig
    jumbo secrets DIR --rig R --router-host H                       every secret of a deployment

and those of :mod:`controller.cli` (plan, register, report, controller, urdf), :mod:`sim.cli`
(hub, sim) and :mod:`server.cli` (serve, user, router, certs).

Exit status: 0 done (every hole reachable, for ``plan check``), 1 some hole not reachable or a
round not finished, 2 bad input (the message names the file and the field).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any, TextIO

from controller import cli as controller_cli
from controller.cli import REPORT_EXT, registration
from controller.commandline import (
    EXIT_OK,
    EXIT_UNREACHABLE,
    RIG_HELP,
    Subparsers,
    add_sequence_options,
    penetration_m_s,
    precedence,
    run,
)
from controller.commandline import build_parser as _build_parser
from controller.errors import JumboError
from controller.plans import Plan, dump_plan, load_plan
from controller.report_render import ReportFormat
from controller.rig_model import RigModel, load_rig
from controller.sequencing import describe, in_order, sequence_plan
from controller.survey import plan_to_rig
from controller.timing import hole_phase_s, round_time
from controller.tolerance import tolerance_fields
from controller.wire import EventKind
from server import cli as server_cli
from sim import cli as sim_cli
from sim.cli import add_true_rig_options, true_rig_seed

_PLANS = Path(__file__).resolve().parent.parent / "plans"


RoundOutcome = tuple[
    str,
    list[str],
    list[dict[str, str]],
    dict[str, Any],
    list[dict[str, Any]],
    float,
    float,
    dict[str, Any] | None,
]


def _round_in_process(
    args: argparse.Namespace, rig: RigModel, plan: Plan, sigma_m: dict[str, float]
) -> RoundOutcome:
    import tempfile

    from jumbo.faults import Injection, parse_spec
    from jumbo.localround import LocalRound

    injection = Injection(parse_spec(args.inject), rig) if args.inject else None
    if injection and injection.spec.hole and injection.spec.hole not in {h.id for h in plan.holes}:
        raise JumboError(f"--inject {args.inject}: the plan has no hole {injection.spec.hole!r}")
    scan = (
        Path(tempfile.mkdtemp(prefix="jumbo-scan-")) / "face-scan.ply" if args.face_scan else None
    )
    local = LocalRound(
        rig,
        plan,
        args.face,
        args.seed,
        true_rig_seed=true_rig_seed(args),
        scan_file=scan,
        paper_faithful=args.paper_faithful,
        registration_sigma_m=sigma_m,
    )
    n = len(plan.holes)

    def progress(r: LocalRound) -> None:
        seq = r.loop.seq
        _progress_line(
            min(seq.index + 1, n), n, len(seq.drilled) + len(seq.skipped), seq.phase.name, r.t_s
        )

    try:
        res = local.run(
            speed=args.speed,
            progress=progress if _show_progress(args) else None,
            watcher=injection,
        )
    finally:
        if injection is not None:
            injection.close()
        local.close()
        if scan is not None:
            shutil.rmtree(scan.parent, ignore_errors=True)  # the scan was read at the start
    return (
        res.status,
        res.drilled,
        res.skipped,
        res.as_drilled,
        res.events,
        res.sim_time_s,
        res.wall_time_s,
        injection.result.as_json() if injection else None,
    )


def _scanned(path: Path, plan: Plan, timeout_s: float = 30.0) -> dict[str, dict[str, Any]]:
    """Each hole's scanned rock on its axis, from the simulated scanner's file (written whole,
    once, when the simulator starts)."""
    import time

    from controller.facescan import load_scan, scan_fields

    end = time.monotonic() + timeout_s
    while not path.exists():
        if time.monotonic() > end:
            raise JumboError(f"{path}: the simulated scanner wrote no face scan")
        time.sleep(0.1)
    return scan_fields(load_scan(path), [(h.id, h.collar, h.toe) for h in plan.holes])


def _round_processes(
    args: argparse.Namespace, plan: Plan, sigma_m: dict[str, float]
) -> RoundOutcome:
    """Hub, simulated rig and controller as child processes; the round driven over Zenoh."""
    import tempfile
    import time

    from jumbo.processes import RigProcesses, supervised_console
    from server.link import RigClient

    workdir = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="jumbo-round-"))
    workdir.mkdir(parents=True, exist_ok=True)
    plan_file = workdir / "plan-rig.json"
    plan_file.write_text(dump_plan(plan, "json"), encoding="utf-8")
    from controller.approval import derive_rig_key, ensure_key, holes_digest, sign, write_rig_key
    from controller.zenoh_access import ensure_install

    key = ensure_key(workdir / "command.key")  # this process signs, as the server would
    rig_id = "r1"
    identities = ensure_install(workdir / "zenoh", [rig_id])  # and logs in as the console
    rp = RigProcesses(
        plan_file,
        workdir,
        face=args.face,
        seed=args.seed,
        true_rig_seed=true_rig_seed(args),
        rig_file=Path(args.rig) if args.rig else None,
        time_scale=args.speed or 1.0,
        face_scan=args.face_scan,
        paper_faithful=args.paper_faithful,
        rig_id=rig_id,
        command_key=write_rig_key(key, rig_id, workdir / f"rig-{rig_id}.key"),
        zenoh_identities=identities,
    )
    client: RigClient | None = None
    wall0 = time.monotonic()
    n = len(plan.holes)
    try:
        rp.start_all()
        client = supervised_console(rp, identities, key)
        scanned = _scanned(rp.face_scan_file, plan) if args.face_scan else {}
        held = tolerance_fields(
            [h.type for h in plan.holes], [sigma_m.get(h.id) for h in plan.holes]
        )
        holes = [
            {"id": h.id, "collar": h.collar, "toe": h.toe, **scanned.get(h.id, {}), **tol}
            for h, tol in zip(plan.holes, held, strict=True)
        ]
        round_id = f"round-{int(time.time())}"
        approval = sign(
            derive_rig_key(key, rp.rig_id),
            "start",
            rp.rig_id,
            round_id,
            "jumbo round",
            time.time(),
            holes_digest(holes),
        )
        reply = client.command(
            "start", {"round_id": round_id, "holes": holes, "approval": approval}
        )
        if not reply.ok:
            raise JumboError(f"start refused: {reply.reason}")
        while True:
            dead = rp.dead()
            if dead:
                raise JumboError(f"{dead}; the other processes were stopped (logs in {workdir})")
            st = client.state
            if st is not None and st.phase in ("DONE", "ABORTED", "FAULT", "ESTOP"):
                break
            if st is not None and _show_progress(args):
                _progress_line(
                    min(len(st.drilled) + len(st.skipped) + 1, n),
                    n,
                    len(st.drilled) + len(st.skipped),
                    st.phase,
                    st.t_s,
                )
            time.sleep(0.2)
        st = client.state
        assert st is not None
        status = {"DONE": "done", "ABORTED": "aborted"}.get(
            st.phase, f"{st.phase.lower()}: {'; '.join(st.faults)}"
        )
        events = [{"kind": e.kind, "t_s": e.t_s, **e.data} for e in client.events]
        survey = (
            json.loads(rp.as_drilled.read_text(encoding="utf-8"))
            if rp.as_drilled.exists()
            else {"frame": "rig", "holes": []}
        )
        return (
            status,
            list(st.drilled),
            list(st.skipped),
            survey,
            events,
            st.t_s,
            time.monotonic() - wall0,
            None,
        )
    except KeyboardInterrupt:
        if client is not None:
            client.command("estop", {"reason": "Ctrl-C"}, timeout_s=1.0)
        raise
    finally:
        if client is not None:
            client.close()
        rp.stop()


def _show_progress(args: argparse.Namespace) -> bool:
    return bool(args.progress or (not args.json and sys.stderr.isatty()))


def _progress_line(hole: int, n: int, done: int, phase: str, t_s: float) -> None:
    bar = "#" * round(20 * done / n) + "-" * (20 - round(20 * done / n))
    sys.stderr.write(f"\r[{bar}] hole {hole} of {n}  {phase:<13} sim {t_s:7.1f} s")
    sys.stderr.flush()


def cmd_round(args: argparse.Namespace, out: TextIO) -> int:
    """A whole round against the simulated rig: three processes over CAN and Zenoh, or in one."""
    from controller.plans.asdrilled import dump_as_drilled, validate_as_drilled
    from controller.report import build_report
    from controller.report_render import render_report

    rig = load_rig(args.rig)
    if args.paper_faithful:
        args.face_scan = False  # the paper's Algorithm 1 knew nothing of the rock before contact
    if args.paper_faithful and rig.calibration is not None:
        rig = load_rig(None)  # the paper's model: the drawing, no calibration or compensation
        args.rig = None  # and so for the controller process too
    plan = load_plan(args.plan)
    sigma_m: dict[str, float] = {}  # the registration's 1σ at each collar, with a survey
    if args.survey:
        reg = registration(args.survey, rig)
        ids = [h.id for h in plan.holes]
        sigma_m = dict(zip(ids, map(float, reg.point_sigma_m(plan.collars_m())), strict=True))
        plan = plan_to_rig(plan, reg)
    elif plan.frame != "rig":
        raise JumboError(f"{args.plan}: the plan is in the plan (site) frame; give --survey SURVEY")
    if args.paper_faithful:
        args.sequence = "plan"  # the paper drilled its holes in the plan's order
    sequence = sequence_plan(
        rig, plan, args.sequence, precedence(args), paper_faithful=args.paper_faithful
    )
    plan = in_order(plan, sequence.ids)
    n = len(plan.holes)
    if not args.in_process:
        if args.inject:
            raise JumboError("--inject needs --in-process (faults go in at a simulated instant)")
        if args.speed not in (0.0, 1.0):
            raise JumboError(
                f"--speed {args.speed:g}: the three processes run at real time only (the CAN "
                "hub carries every frame in real time, and the controller judges feedback "
                "freshness in real milliseconds); use --in-process for simulated time"
            )
    try:
        if args.in_process:
            status, drilled_ids, skipped, survey_doc, events, sim_s, wall_s, fault = (
                _round_in_process(args, rig, plan, sigma_m)
            )
        else:
            status, drilled_ids, skipped, survey_doc, events, sim_s, wall_s, fault = (
                _round_processes(args, plan, sigma_m)
            )
    except KeyboardInterrupt:
        sys.stderr.write("\njumbo round: interrupted; every process stopped\n")
        return 130
    if _show_progress(args):
        sys.stderr.write("\n")
    drilled = (
        validate_as_drilled(survey_doc, "simulated as-drilled survey")
        if survey_doc["holes"]
        else None
    )
    report = (
        dataclasses.replace(build_report(plan, drilled), timings=hole_phase_s(events))
        if drilled is not None
        else None
    )
    if args.report and report is not None:
        fmt: ReportFormat = REPORT_EXT.get(Path(args.report).suffix.lower(), "json")
        Path(args.report).write_text(render_report(report, fmt), encoding="utf-8")
    if args.as_drilled and drilled is not None:
        fmt_ad = {".csv": "csv", ".xml": "iredes"}.get(Path(args.as_drilled).suffix.lower(), "json")
        Path(args.as_drilled).write_text(dump_as_drilled(drilled, fmt_ad), encoding="utf-8")
    live = [
        {"id": e["hole"], "e_m": e["e_m"], "verdict": e.get("verdict"), "reason": e.get("reason")}
        for e in events
        if e["kind"] == EventKind.HOLE_COLLARED
    ]
    timing = round_time(events, len(drilled_ids))
    predicted = next(
        (e.get("predicted_s") for e in events if e["kind"] == EventKind.ROUND_STARTED), None
    )
    mean_e = report.summary.mean_e if report else None
    max_e = report.summary.max_e if report else None
    summary = {
        "status": status,
        "drilled": drilled_ids,
        "skipped": skipped,
        "mean_e": mean_e,
        "max_e": max_e,
        "mean_e_across": report.summary.mean_e_across if report else None,
        "holes": [
            {"id": h.id, "e": h.e, "dx": h.dx, "dy": h.dy, "dz": h.dz, "e_across": h.e_across}
            for h in report.holes
        ]
        if report
        else [],
        "live_deviation": live,
        "slides": [
            {k: e[k] for k in ("hole", "attempt", "travel_m", "lateral_m", "limit_m", "action")}
            for e in events
            if e["kind"] == EventKind.HOLE_SLID
        ],
        "face": args.face,
        "seed": args.seed,
        "true_rig_seed": true_rig_seed(args),
        "rig": {"name": rig.name, "calibrated": rig.calibration is not None},
        "mode": "in-process" if args.in_process else "processes",
        "sim_time_s": sim_s,
        "face_scan": bool(args.face_scan),
        "phase_s": {p: round(s, 2) for p, s in timing.phase_s.items()},
        "non_drilling_s_per_hole": timing.non_drilling_s_per_hole,
        "round_s": timing.round_s,
        "hole_s": hole_phase_s(events),
        "predicted_round_s": predicted,
        "sequence": {
            "method": sequence.method,
            "order": sequence.ids,
            "move_s": sequence.move_s,
            "plan_order_move_s": sequence.plan_order_move_s,
        },
        "paper_faithful": bool(args.paper_faithful),
        "wall_time_s": wall_s,
        "speed_factor": sim_s / max(wall_s, 1e-9),
    }
    if fault is not None:
        summary["fault"] = fault
    if args.json:
        out.write(json.dumps(summary, indent=2, ensure_ascii=False) + "\n")
    else:
        out.write(
            f"round {status}: {len(drilled_ids)} of {n} holes drilled in {sim_s:.1f} s simulated "
            f"({wall_s:.1f} s wall, x{summary['speed_factor']:.1f}, {summary['mode']})\n"
        )
        for sk in skipped:
            out.write(f"  skipped {sk['id']}: {sk['reason']}\n")
        out.write(describe(sequence) + "\n")
        if predicted is not None:
            out.write(
                f"round time: {timing.round_s:.1f} s, predicted at the start {predicted:.1f} s "
                f"({(predicted / timing.round_s - 1) * 100:+.1f} %)\n"
                if timing.round_s > 0
                else f"round time predicted at the start: {predicted:.1f} s\n"
            )
        if timing.non_drilling_s_per_hole is not None:
            per = ", ".join(f"{p} {s:.1f}" for p, s in timing.phase_s.items() if p in PHASE_ORDER)
            out.write(
                f"time around drilling: {timing.non_drilling_s_per_hole:.1f} s per hole "
                f"(phase totals, s: {per}){'; face scanned' if args.face_scan else ''}\n"
            )
        if fault is not None:
            out.write(_fault_line(fault) + "\n")
        if mean_e is not None and max_e is not None:
            out.write(
                f"as-drilled (simulator's survey): mean e {mean_e * 100:.1f} cm, max {max_e * 100:.1f} cm\n"
            )
    if fault is not None:
        return EXIT_OK if fault["passed"] else EXIT_UNREACHABLE
    return EXIT_OK if status == "done" else EXIT_UNREACHABLE


PHASE_ORDER = ("RETRACT", "MOVE", "APPROACH", "COLLAR", "DRILL", "RETRACT_DRILL")


def _ms(t: float | None, t0: float | None) -> str:
    return "-" if t is None or t0 is None else f"{(t - t0) * 1000:.0f}"


def _fault_line(f: dict[str, Any]) -> str:
    t0 = f["injected_at_s"]
    return (
        f"{f['spec']:<34} {f['phase']:<13} {f['hole'] or '-':>4} "
        f"{_ms(f['observable_at_s'], t0):>6} {_ms(f['stopped_at_s'], t0):>6} "
        f"{f['max_tool_displacement_m'] * 100:6.1f}  {f['stopped_in'] or '-':<7} "
        f"{'pass' if f['passed'] else 'FAIL'}  {f['reason'] or f['verdict']}"
    )


def cmd_calibrate(args: argparse.Namespace, out: TextIO) -> int:
    """Measure (in process, or from a file), identify, write the calibrated rig file."""
    from controller.calibration import FEED_TILT_NAMES, calibrated_rig_text
    from controller.errors import CalibrationError
    from controller.rig_model import DEFAULT_RIG_PATH
    from jumbo.calibrate import calibrate, read_survey, survey_in_process, survey_processes

    rig_path = Path(args.rig) if args.rig else DEFAULT_RIG_PATH
    rig = load_rig(args.rig)
    if args.measurements:
        survey = read_survey(Path(args.measurements))
        where = args.measurements
    elif args.in_process:
        plan = load_plan(args.plan)
        if plan.frame != "rig":
            raise JumboError(f"{args.plan}: jumbo calibrate needs a plan in the rig frame")

        def measured(k: int, n: int, t_s: float) -> None:  # about 90 s in all: say how far
            sys.stderr.write(f"jumbo calibrate: pose {k} of {n} measured ({t_s:.0f} s simulated)\n")

        survey = survey_in_process(
            rig, plan, args.face, args.seed, true_rig_seed(args), args.poses, args.sigma, measured
        )
        where = f"the simulated rig (true rig {true_rig_seed(args)}), in process"
    elif args.processes:
        plan = load_plan(args.plan)
        if plan.frame != "rig":
            raise JumboError(f"{args.plan}: jumbo calibrate needs a plan in the rig frame")
        workdir = (
            Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="jumbo-cal-"))
        )

        def held(k: int, n: int, t_s: float) -> None:
            sys.stderr.write(f"jumbo calibrate: pose {k} of {n} measured (rig time {t_s:.0f} s)\n")

        survey = survey_processes(
            rig,
            plan,
            workdir,
            Path(args.rig) if args.rig else None,
            args.face,
            args.seed,
            true_rig_seed(args),
            args.poses,
            args.sigma,
            held,
        )
        where = (
            f"the simulated rig (true rig {true_rig_seed(args)}) and its total station, "
            "over the processes"
        )
    else:
        raise CalibrationError(
            "give --in-process or --processes (the simulated rig) or --measurements FILE"
        )
    if args.save_measurements:
        Path(args.save_measurements).write_text(json.dumps(survey.to_json()), encoding="utf-8")
    cal = calibrate(rig, survey)
    text = calibrated_rig_text(
        rig_path.read_text(encoding="utf-8"),
        rig,
        cal,
        f"jumbo calibrate: {len(survey.poses)} poses from {where}",
    )
    Path(args.out).write_text(text, encoding="utf-8")
    load_rig(args.out)  # what it wrote loads
    summary = {
        "out": args.out,
        "poses": cal.poses,
        "left_out": survey.left_out,
        "residual_rms_m": cal.residual_rms_m,
        "residual_max_m": cal.residual_max_m,
        "condition": cal.condition,
        "parameters": {
            n: {"value": float(v), "sigma": float(s)}
            for n, v, s in zip(cal.names, cal.values, cal.sigma, strict=True)
        },
        "feed_tilt": None
        if cal.feed_tilt is None
        else {
            "poses": cal.feed_tilt.poses,
            "residual_rms_rad": cal.feed_tilt.residual_rms_rad,
            "parameters": {
                n: {"value": float(v), "sigma": float(s)}
                for n, v, s in zip(
                    FEED_TILT_NAMES, cal.feed_tilt.values, cal.feed_tilt.sigma, strict=True
                )
            },
        },
    }
    if args.json:
        out.write(json.dumps(summary, indent=2) + "\n")
    else:
        out.write(
            f"{args.out}: calibrated from {cal.poses} poses"
            f"{f' ({len(survey.left_out)} left out)' if survey.left_out else ''}; residual rms "
            f"{cal.residual_rms_m * 1000:.2f} mm (max {cal.residual_max_m * 1000:.2f} mm), "
            f"condition {cal.condition:.3g}\n"
        )
        for why in survey.left_out:
            out.write(f"  left out: {why}\n")
        tilt = cal.feed_tilt
        out.write(
            "  the feed's turn under load: not measured (no pose measured pressed)\n"
            if tilt is None
            else f"  the feed's turn under load: from {tilt.poses} poses pressed, fit rms "
            f"{tilt.residual_rms_rad * 1000:.2f} mrad\n"
        )
        for n, v, s in zip(cal.names, cal.values, cal.sigma, strict=True):
            if n.endswith(".zero"):
                out.write(f"  {n:24s} {v * 1000:+8.3f} ± {s * 1000:.3f} (mrad or mm)\n")
    return EXIT_OK


def cmd_faults(args: argparse.Namespace, out: TextIO) -> int:
    """The fault matrix in simulated time: every kind in every active phase, one row each."""
    import time

    from jumbo.faults import matrix_specs, parse_spec, run_matrix

    rig = load_rig(args.rig)
    plan = load_plan(args.plan)
    if plan.frame != "rig":
        raise JumboError(f"{args.plan}: jumbo faults needs a plan in the rig frame")
    specs = [parse_spec(s) for s in args.only] if args.only else matrix_specs(plan)
    t0 = time.perf_counter()
    rows = [
        r.as_json() for r in run_matrix(rig, plan, specs, args.face, args.seed, true_rig_seed(args))
    ]
    wall = time.perf_counter() - t0
    passed = sum(r["passed"] for r in rows)
    if args.json:
        doc = {
            "plan": args.plan,
            "rows": rows,
            "passed": passed,
            "cases": len(rows),
            "wall_s": wall,
        }
        out.write(json.dumps(doc, indent=2) + "\n")
    else:
        out.write(
            f"{'fault':<34} {'phase':<13} {'hole':>4} {'shows':>6} {'stop':>6} {'moved':>6}  "
            f"{'stop in':<7} {'row':<4}  reason\n"
            f"{'':<34} {'':<13} {'':>4} {'ms':>6} {'ms':>6} {'cm':>6}\n"
        )
        for r in rows:
            out.write(_fault_line(r) + "\n")
        out.write(f"{passed} of {len(rows)} rows pass ({wall:.1f} s wall)\n")
    return EXIT_OK if passed == len(rows) else EXIT_UNREACHABLE


def cmd_up(args: argparse.Namespace, out: TextIO) -> int:
    from jumbo.up import UpConfig, run_up

    rig = load_rig(None)
    face_plan = load_plan(args.face_plan)
    if args.face_survey:
        face_plan = plan_to_rig(face_plan, registration(args.face_survey, rig))
    elif face_plan.frame != "rig":
        raise JumboError(
            f"{args.face_plan}: the face plan is in the site frame; give --face-survey"
        )
    rig_ids = tuple(r.strip() for r in args.rigs.split(",") if r.strip())
    if not rig_ids:
        raise JumboError("--rigs: give at least one rig id")
    if args.rig and len(rig_ids) > 1:
        raise JumboError(
            "--rig: a calibrated rig file is one machine's; with several rigs, each needs its own"
        )
    return run_up(
        UpConfig(
            data_dir=Path(args.data),
            host=args.host,
            port=args.port,
            rig_ids=rig_ids,
            face_plan=Path(args.face_plan),
            face_plan_rig=face_plan,
            face=args.face,
            seed=args.seed,
            true_rig_seed=true_rig_seed(args),
            rig_file=Path(args.rig) if args.rig else None,
            sim=not args.no_sim,
            can_interface=args.can_interface,
            can_channel=args.can_channel,
            viewer=not args.no_viewer,
            penetration_m_s=args.penetration,
            router=args.router,
        ),
        out,
    )


def cmd_secrets(args: argparse.Namespace, out: TextIO) -> int:
    """Every secret of a deployment across hosts or containers, in one folder (0700): the Zenoh
    identities, the TLS authority and router certificate, the command key, the session secret.
    Kept when they exist; each service is given only the files it needs (docker/compose.yaml)."""
    import os

    from controller.approval import ensure_key, write_rig_key
    from controller.zenoh_access import ensure_install
    from jumbo.up import secret_key_file
    from server.zenoh_tls import ensure_certs

    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    ids = ensure_install(folder / "zenoh", args.rig)
    certs = ensure_certs(folder / "tls", args.router_host)
    master = ensure_key(folder / "command.key")
    rig_keys = [write_rig_key(master, r, folder / f"rig-{r}.key") for r in args.rig]
    secret_key_file(folder)
    out.write(
        f"{folder}: zenoh/ ({', '.join(p.name for p in sorted(ids.folder.glob('*.cred')))}, "
        f"users.txt), tls/ ({certs.ca.name}, {certs.certificate.name}, "
        f"{certs.private_key.name}), command.key (the server's), "
        f"{', '.join(p.name for p in rig_keys)} (each rig's controller its own), secret.key\n"
    )
    return EXIT_OK


def add_commands(sub: Subparsers) -> None:
    rnd = sub.add_parser(
        "round",
        help="drill a whole round against the simulated rig (hub, sim and controller processes)",
    )
    rnd.add_argument("plan")
    rnd.add_argument("--survey", help="target survey, for a plan in the site frame")
    rnd.add_argument("--face", choices=("smooth", "rough"), default="smooth")
    rnd.add_argument(
        "--speed",
        type=float,
        default=0.0,
        help="in-process: pace at N x real time (default 0: as fast as possible); processes: time scale (default 1)",
    )
    rnd.add_argument(
        "--in-process",
        action="store_true",
        help="controller and simulator in this process, simulated time",
    )
    rnd.add_argument(
        "--workdir", help="processes: folder for logs, journal and the as-drilled survey"
    )
    rnd.add_argument("--seed", type=int, default=1)
    add_true_rig_options(rnd)
    rnd.add_argument("--report", help="write the accuracy report (.json, .csv, .html, .xml)")
    rnd.add_argument(
        "--as-drilled", help="write the simulator's as-drilled survey (.json, .csv or .xml DRPQual)"
    )
    rnd.add_argument("--json", action="store_true", help="print a summary object")
    rnd.add_argument(
        "--progress", action="store_true", help="progress bar even when not on a terminal"
    )
    rnd.add_argument(
        "--inject",
        metavar="KIND[:ARGS]@PHASE[:HOLE][+S]",
        help="in-process: inject one fault, e.g. stuck_valve:boom_slew:0.9@DRILL:2; the JSON gains 'fault'",
    )
    rnd.add_argument(
        "--face-scan",
        action="store_true",
        help="the simulated scanner scans the face first (a PLY point cloud in the workdir, "
        "or a temporary folder in-process); each hole is approached fast to 3 cm before the "
        "scanned rock and creeps only there (controller/facescan.py)",
    )
    rnd.add_argument("--rig", help=RIG_HELP + "; a calibrated one (jumbo calibrate) aims better")
    rnd.add_argument(
        "--paper-faithful",
        action="store_true",
        help="the paper's controller: the rig file's drawing (a calibrated --rig is set aside "
        "for the packaged drawing), no compensation, no face scan, the holes in the plan's order "
        "through a strictly sequential Algorithm 1; the baseline every gain is measured against",
    )
    add_sequence_options(rnd)
    rnd.set_defaults(func=cmd_round)
    cal = sub.add_parser(
        "calibrate",
        help="drive the boom through designed poses, measure its targets, write a calibrated rig file",
    )
    cal.add_argument("--out", required=True, help="the calibrated rig file to write (TOML)")
    cal.add_argument("--rig", help=RIG_HELP + " (its drawing: not a calibrated file)")
    cal.add_argument(
        "--in-process", action="store_true", help="against the simulated rig, in this process"
    )
    cal.add_argument(
        "--processes",
        action="store_true",
        help="against the simulated rig as a real one is calibrated: the hub, the simulator with "
        "its total station and the controller as processes; the controller drives the poses",
    )
    cal.add_argument("--workdir", help="--processes: where the processes' logs go")
    cal.add_argument(
        "--measurements", help="a total-station file of readings and targets (a real rig)"
    )
    cal.add_argument("--save-measurements", help="keep the measurements as such a file")
    cal.add_argument(
        "--plan",
        default=str(_PLANS / "traelen.json"),
        help="in process: the plan whose rock the poses keep clear of",
    )
    cal.add_argument("--face", choices=("smooth", "rough"), default="smooth")
    cal.add_argument("--seed", type=int, default=1)
    cal.add_argument("--poses", type=int, default=24, help="how many poses (at least 20)")
    cal.add_argument(
        "--sigma", type=float, default=0.001, help="the total station's noise, m per coordinate"
    )
    cal.add_argument("--json", action="store_true", help="print the identified parameters")
    add_true_rig_options(cal)
    cal.set_defaults(func=cmd_calibrate)
    flt = sub.add_parser(
        "faults", help="the fault matrix in simulated time: every fault kind in every phase"
    )
    flt.add_argument("--plan", default=str(_PLANS / "traelen.json"), help="a rig-frame plan")
    flt.add_argument("--face", choices=("smooth", "rough"), default="smooth")
    flt.add_argument("--seed", type=int, default=1)
    add_true_rig_options(flt)
    flt.add_argument(
        "--only", action="append", default=[], metavar="SPEC", help="just these faults (repeatable)"
    )
    flt.add_argument("--json", action="store_true", help="one object with every row")
    flt.add_argument("--rig", help=RIG_HELP)
    flt.set_defaults(func=cmd_faults)
    up = sub.add_parser(
        "up", help="the whole system on this machine: server, controller, simulator"
    )
    up.add_argument("--data", default="var/up", help="data directory (database, journals, logs)")
    up.add_argument("--host", default="127.0.0.1", help="bind address (default loopback only)")
    up.add_argument("--port", type=int, default=8000)
    up.add_argument("--rigs", default="r1", help="rig ids, comma-separated (one controller each)")
    up.add_argument(
        "--face-plan",
        default=str(Path(__file__).resolve().parent.parent / "plans" / "traelen.json"),
        help="plan whose collars the simulated rock is built from (default plans/traelen.json)",
    )
    up.add_argument("--face-survey", help="survey, when the face plan is in the site frame")
    up.add_argument("--face", choices=("smooth", "rough"), default="rough")
    up.add_argument("--seed", type=int, default=1)
    add_true_rig_options(up)
    up.add_argument(
        "--rig", help=RIG_HELP + " for the controllers (a calibrated one from jumbo calibrate)"
    )
    up.add_argument(
        "--no-sim", action="store_true", help="a real rig: no simulator or hub, CAN from below"
    )
    up.add_argument("--can-interface", default="socketcan")
    up.add_argument("--can-channel", default="can0")
    up.add_argument("--no-viewer", action="store_true", help="no 3D view (viser)")
    up.add_argument(
        "--router",
        action="store_true",
        help="a Zenoh router between the server and the controllers (a fleet as a site runs it)",
    )
    up.add_argument(
        "--penetration",
        type=penetration_m_s,
        help="the simulated rock's penetration rate m/s (default 0.05, hard gneiss; 0.5 drills "
        "a 5 m hole in 10 s); the controllers predict the round with it, as a site knows its rock",
    )
    up.set_defaults(func=cmd_up)
    secrets_p = sub.add_parser(
        "secrets", help="every secret of a multi-host deployment in one folder (compose)"
    )
    secrets_p.add_argument("out", help="folder (made 0700)")
    secrets_p.add_argument("--rig", action="append", required=True, help="a rig id (repeatable)")
    secrets_p.add_argument(
        "--router-host",
        action="append",
        required=True,
        help="a name or address the router is reached by (repeatable)",
    )
    secrets_p.set_defaults(func=cmd_secrets)


ADDERS = (controller_cli.add_commands, sim_cli.add_commands, server_cli.add_commands, add_commands)


def build_parser() -> argparse.ArgumentParser:
    return _build_parser("jumbo", ADDERS)


def main(argv: list[str] | None = None, out: TextIO | None = None) -> int:
    return run("jumbo", ADDERS, argv, out)


if __name__ == "__main__":
    sys.exit(main())
