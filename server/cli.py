"""The ``jumbo`` command line.

    jumbo plan check PLAN [--survey SURVEY] [--json] [--rig RIG]   reachability of every hole
    jumbo plan schema                                               JSON Schema of a plan file
    jumbo plan convert IN OUT [--to json|csv|iredes]                between plan formats
    jumbo register SURVEY [--json] [--rig RIG] [--rms-tol M]        T_rig_plan from a target survey
    jumbo report --plan PLAN --as-drilled FILE [--survey SURVEY]
                 [--format json|csv|html|iredes] [-o FILE] [--tolerance TYPE=M ...]
    jumbo round PLAN [--survey S] [--face smooth|rough] [--speed N] [--seed N]
                [--report FILE] [--as-drilled FILE] [--json]          a round on the simulated rig
                [--in-process [--inject KIND[:ARGS]@PHASE[:HOLE]]]    … in one process, one fault
    jumbo faults [--json] [--plan P] [--only SPEC ...]              the fault matrix, simulated time
    jumbo urdf [-o FILE] [--rig RIG]                                the boom as URDF
    jumbo up [--data DIR] [--port N] [--rigs r1,r2] [--face-plan P]   the whole system, simulated rig
    jumbo serve                                                     the server alone (JUMBO_* settings)
    jumbo user add NAME --role viewer|operator|admin [--data DIR]    a user (password from stdin)
    jumbo hub | sim | controller                                    the rig-side processes

Exit status: 0 done (every hole reachable, for ``plan check``), 1 some hole not reachable,
2 bad input (the message names the file and the field).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from controller.errors import JumboError
from controller.model import RigModel, load_rig
from controller.plans import FORMATS, Format, HoleType, Plan, dump_plan, load_plan, plan_json_schema
from controller.reach import HoleReach, check_holes
from controller.realtime import DEFAULT_PRIORITY as DEFAULT_RT_PRIORITY
from controller.report_render import ReportFormat
from controller.survey import Registration, load_survey, plan_to_rig, register

EXIT_OK = 0
_PLANS = Path(__file__).resolve().parent.parent / "plans"
EXIT_UNREACHABLE = 1
EXIT_BAD_INPUT = 2


def _registration(survey_path: str, rig: RigModel, rms_tol: float | None = None) -> Registration:
    return register(load_survey(survey_path), rig, survey_path, rms_tol)


def _print_registration(reg: Registration, out: TextIO) -> None:
    out.write(
        f"registration: RMS {reg.rms_m * 1e3:.1f} mm (tolerance {reg.rms_tolerance_m * 1e3:.1f} mm)\n"
    )
    for t in reg.targets:
        r = ", ".join(f"{v * 1e3:+.1f}" for v in t.residual_m)
        out.write(f"  {t.stage:<5}{t.name:<8}residual {t.error_m * 1e3:6.1f} mm  ({r})\n")
    out.write(
        "T_rig_plan =\n"
        + "\n".join("  " + " ".join(f"{v:14.6f}" for v in row) for row in reg.T_rig_plan)
        + "\n"
    )
    for w in reg.warnings:
        out.write(f"warning: {w}\n")


def _print_check_table(
    plan_path: str, rig: RigModel, results: list[HoleReach], sigma_m: np.ndarray | None, out: TextIO
) -> None:
    n_ok = sum(r.reachable for r in results)
    out.write(
        f"{plan_path}: {len(results)} holes, rig {rig.name}, nominal standoff {rig.standoff_m:.2f} m\n"
    )
    head = (
        "hole",
        "reach",
        "θ1 rad",
        "θ2 rad",
        "θ3 m",
        "θ4 rad",
        "θ5 rad",
        "θ6 rad",
        "θ7 m",
        "iter",
        "collar mm",
        "axis µrad",
    )
    line = (
        f"{head[0]:<8}{head[1]:<6}"
        + "".join(f"{h:>9}" for h in head[2:9])
        + f"{head[9]:>6}{head[10]:>11}{head[11]:>11}"
    )
    out.write(line + ("   reg 1σ mm" if sigma_m is not None else "") + "\n")
    for i, r in enumerate(results):
        q = "".join(f"{v:>9.4f}" for v in r.joints)
        row = (
            f"{r.id:<8}{'yes' if r.reachable else 'NO':<6}{q}{r.feeder_telescope_m:>9.3f}"
            f"{r.iterations:>6}{r.collar_error_m * 1e3:>11.4f}{r.axis_error_rad * 1e6:>11.3f}"
        )
        out.write(row + (f"{sigma_m[i] * 1e3:>12.1f}" if sigma_m is not None else "") + "\n")
        if not r.reachable:
            out.write(f"        └ {r.reason}\n")
    out.write(f"{n_ok} of {len(results)} holes reachable.\n")


def cmd_plan_check(args: argparse.Namespace, out: TextIO) -> int:
    rig = load_rig(args.rig)
    plan = load_plan(args.plan)
    reg: Registration | None = None
    sigma: np.ndarray | None = None
    if args.survey:
        if plan.frame == "rig":
            raise JumboError(
                f"{args.plan}: the plan is already in the rig frame; --survey registers plans in the plan frame"
            )
        reg = _registration(args.survey, rig)
        sigma = reg.point_sigma_m(plan.collars_m())
        plan = plan_to_rig(plan, reg)
    elif plan.frame != "rig":
        raise JumboError(
            f"{args.plan}: the plan is in the plan (site) frame; give --survey SURVEY to place the rig in it"
        )
    results = check_holes(rig, [h.id for h in plan.holes], plan.collars_m(), plan.toes_m())
    if args.json:
        holes = []
        for i, r in enumerate(results):
            d: dict[str, Any] = asdict(r) | {"joints": list(r.joints)}
            if sigma is not None:
                d["registration_sigma_m"] = float(sigma[i])
            holes.append(d)
        doc: dict[str, Any] = {
            "plan": str(args.plan),
            "rig": rig.name,
            "joint_names": list(rig.joint_names),
            "holes": holes,
            "summary": {"holes": len(results), "reachable": sum(r.reachable for r in results)},
        }
        if reg is not None:
            doc["registration"] = reg.to_json()
        out.write(json.dumps(doc, indent=2, ensure_ascii=False) + "\n")
    else:
        if reg is not None:
            _print_registration(reg, out)
        _print_check_table(str(args.plan), rig, results, sigma, out)
    return EXIT_OK if all(r.reachable for r in results) else EXIT_UNREACHABLE


def cmd_plan_schema(args: argparse.Namespace, out: TextIO) -> int:
    out.write(plan_json_schema())
    return EXIT_OK


def _format_of(path: str, given: str | None) -> Format:
    if given:
        return given  # type: ignore[return-value]
    ext = Path(path).suffix.lower()
    return {".csv": "csv", ".xml": "iredes"}.get(ext, "json")  # type: ignore[return-value]


def cmd_plan_convert(args: argparse.Namespace, out: TextIO) -> int:
    plan: Plan = load_plan(args.input)
    text = dump_plan(plan, _format_of(args.output, args.to))
    Path(args.output).write_text(text, encoding="utf-8")
    out.write(f"{args.input} → {args.output}: {len(plan.holes)} holes\n")
    return EXIT_OK


def cmd_register(args: argparse.Namespace, out: TextIO) -> int:
    reg = _registration(args.survey, load_rig(args.rig), args.rms_tol)
    if args.json:
        out.write(json.dumps(reg.to_json(), indent=2, ensure_ascii=False) + "\n")
    else:
        _print_registration(reg, out)
    return EXIT_OK


def _tolerances(items: list[str]) -> dict[HoleType, float]:
    tol = {}
    for item in items:
        kind, _, value = item.partition("=")
        try:
            tol[HoleType(kind.strip().lower())] = float(value)
        except ValueError:
            raise JumboError(
                f"--tolerance {item!r}: expected TYPE=METRES with TYPE one of {', '.join(t.value for t in HoleType)}"
            ) from None
        if not 0 < tol[HoleType(kind.strip().lower())] < 10:
            raise JumboError(f"--tolerance {item!r}: metres between 0 and 10 expected")
    return tol


_REPORT_EXT: dict[str, ReportFormat] = {
    ".html": "html",
    ".htm": "html",
    ".csv": "csv",
    ".xml": "iredes",
}


def cmd_report(args: argparse.Namespace, out: TextIO) -> int:
    from controller.plans.asdrilled import load_as_drilled
    from controller.report import build_report
    from controller.report_render import render_report

    plan = load_plan(args.plan)
    drilled = load_as_drilled(args.as_drilled)
    if args.survey and plan.frame == "plan" and drilled.frame == "rig":
        plan = plan_to_rig(plan, _registration(args.survey, load_rig(args.rig)))
    fmt: ReportFormat = args.format or _REPORT_EXT.get(
        Path(args.output or "").suffix.lower(), "json"
    )
    text = render_report(build_report(plan, drilled, _tolerances(args.tolerance)), fmt)
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        out.write(text)
    return EXIT_OK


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


def _round_in_process(args: argparse.Namespace, rig: RigModel, plan: Plan) -> RoundOutcome:
    from server.faults import Injection, parse_spec
    from server.localround import LocalRound

    injection = Injection(parse_spec(args.inject), rig) if args.inject else None
    if injection and injection.spec.hole and injection.spec.hole not in {h.id for h in plan.holes}:
        raise JumboError(f"--inject {args.inject}: the plan has no hole {injection.spec.hole!r}")
    local = LocalRound(rig, plan, args.face, args.seed)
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


def _round_processes(args: argparse.Namespace, plan: Plan) -> RoundOutcome:
    """Hub, simulated rig and controller as child processes; the round driven over Zenoh."""
    import tempfile
    import time

    from controller.link import ZenohConfig
    from server.processes import RigProcesses
    from server.rigclient import RigClient

    workdir = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="jumbo-round-"))
    workdir.mkdir(parents=True, exist_ok=True)
    plan_file = workdir / "plan-rig.json"
    plan_file.write_text(dump_plan(plan, "json"), encoding="utf-8")
    from controller.approval import ensure_key, holes_digest, sign

    key_file = workdir / "command.key"  # this process signs, as the server would
    key = ensure_key(key_file)
    rp = RigProcesses(
        plan_file,
        workdir,
        face=args.face,
        seed=args.seed,
        time_scale=args.speed or 1.0,
        command_key=key_file,
    )
    client: RigClient | None = None
    wall0 = time.monotonic()
    n = len(plan.holes)
    try:
        rp.start_all()
        client = RigClient(rp.rig_id, ZenohConfig(connect=(rp.zenoh_endpoint,)))
        if not client.wait_online(30):
            raise JumboError(
                f"the controller did not come online; see {workdir / 'controller.log'}"
            )
        client.start_heartbeat()
        end = time.monotonic() + 30
        # The controller refuses a start until it has heard this process's heartbeat: wait for
        # its state to say so, not only for the machine.
        while not (client.state and client.state.machine_ok and client.state.supervised):
            if time.monotonic() > end or rp.dead():
                why = rp.dead() or (
                    "no feedback"
                    if not (client.state and client.state.machine_ok)
                    else "our heartbeat not seen by the controller"
                )
                raise JumboError(f"the simulated rig is not ready ({why}); see {workdir}")
            time.sleep(0.1)
        holes = [{"id": h.id, "collar": h.collar, "toe": h.toe} for h in plan.holes]
        round_id = f"round-{int(time.time())}"
        approval = sign(
            key, "start", rp.rig_id, round_id, "jumbo round", time.time(), holes_digest(holes)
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
    plan = load_plan(args.plan)
    if args.survey:
        plan = plan_to_rig(plan, _registration(args.survey, rig))
    elif plan.frame != "rig":
        raise JumboError(f"{args.plan}: the plan is in the plan (site) frame; give --survey SURVEY")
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
                _round_in_process(args, rig, plan)
            )
        else:
            status, drilled_ids, skipped, survey_doc, events, sim_s, wall_s, fault = (
                _round_processes(args, plan)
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
    report = build_report(plan, drilled) if drilled is not None else None
    if args.report and report is not None:
        fmt: ReportFormat = _REPORT_EXT.get(Path(args.report).suffix.lower(), "json")
        Path(args.report).write_text(render_report(report, fmt), encoding="utf-8")
    if args.as_drilled and drilled is not None:
        fmt_ad = {".csv": "csv", ".xml": "iredes"}.get(Path(args.as_drilled).suffix.lower(), "json")
        Path(args.as_drilled).write_text(dump_as_drilled(drilled, fmt_ad), encoding="utf-8")
    live = [{"id": e["hole"], "e_m": e["e_m"]} for e in events if e["kind"] == "hole_collared"]
    mean_e = report.summary.mean_e if report else None
    max_e = report.summary.max_e if report else None
    summary = {
        "status": status,
        "drilled": drilled_ids,
        "skipped": skipped,
        "mean_e": mean_e,
        "max_e": max_e,
        "holes": [{"id": h.id, "e": h.e, "dx": h.dx, "dy": h.dy, "dz": h.dz} for h in report.holes]
        if report
        else [],
        "live_deviation": live,
        "face": args.face,
        "seed": args.seed,
        "mode": "in-process" if args.in_process else "processes",
        "sim_time_s": sim_s,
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
        if fault is not None:
            out.write(_fault_line(fault) + "\n")
        if mean_e is not None and max_e is not None:
            out.write(
                f"as-drilled (simulator's survey): mean e {mean_e * 100:.1f} cm, max {max_e * 100:.1f} cm\n"
            )
    if fault is not None:
        return EXIT_OK if fault["passed"] else EXIT_UNREACHABLE
    return EXIT_OK if status == "done" else EXIT_UNREACHABLE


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


def cmd_faults(args: argparse.Namespace, out: TextIO) -> int:
    """The fault matrix in simulated time: every kind in every active phase, one row each."""
    import time

    from server.faults import matrix_specs, parse_spec, run_matrix

    rig = load_rig(args.rig)
    plan = load_plan(args.plan)
    if plan.frame != "rig":
        raise JumboError(f"{args.plan}: jumbo faults needs a plan in the rig frame")
    specs = [parse_spec(s) for s in args.only] if args.only else matrix_specs(plan)
    t0 = time.perf_counter()
    rows = [r.as_json() for r in run_matrix(rig, plan, specs, args.face, args.seed)]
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
    from server.up import UpConfig, run_up

    rig = load_rig(None)
    face_plan = load_plan(args.face_plan)
    if args.face_survey:
        face_plan = plan_to_rig(face_plan, _registration(args.face_survey, rig))
    elif face_plan.frame != "rig":
        raise JumboError(
            f"{args.face_plan}: the face plan is in the site frame; give --face-survey"
        )
    rig_ids = tuple(r.strip() for r in args.rigs.split(",") if r.strip())
    if not rig_ids:
        raise JumboError("--rigs: give at least one rig id")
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
            sim=not args.no_sim,
            can_interface=args.can_interface,
            can_channel=args.can_channel,
            viewer=not args.no_viewer,
            penetration_m_s=args.penetration,
            router=args.router,
        ),
        out,
    )


def cmd_serve(args: argparse.Namespace, out: TextIO) -> int:
    """The server alone, for a control room: every setting from ``JUMBO_*`` (README)."""
    import uvicorn
    from pydantic import ValidationError

    from server.app import bootstrap, create_app
    from server.settings import Settings

    try:
        settings = Settings()
    except ValidationError as exc:
        raise JumboError(f"server settings: {exc}") from None
    ctx, first_password = bootstrap(settings)
    if first_password:
        out.write(f"first start: admin's one-time password {first_password}\n")
        out.flush()
    uvicorn.run(
        create_app(ctx),
        host=settings.host,
        port=settings.port,
        log_level="warning",
        proxy_headers=bool(settings.trusted_proxies),
        forwarded_allow_ips=list(settings.trusted_proxies) or None,
    )
    return EXIT_OK


def cmd_user_add(args: argparse.Namespace, out: TextIO) -> int:
    import os

    from server.auth import AuthError, add_user
    from server.db import open_database

    data = Path(args.data or os.environ.get("JUMBO_DATA_DIR", "var/up"))
    url = os.environ.get("JUMBO_DATABASE_URL") or f"sqlite:///{(data / 'jumbo.db').resolve()}"
    password = sys.stdin.readline().rstrip("\n")
    db = open_database(url)
    try:
        with db.session() as s:
            add_user(s, args.name, password, args.role)
    except AuthError as exc:
        raise JumboError(f"user {args.name}: {exc}") from None
    out.write(f"user {args.name} added ({args.role})\n")
    return EXIT_OK


def cmd_router(args: argparse.Namespace, out: TextIO) -> int:
    """A Zenoh router (a Python session in router mode) for a fleet."""
    from controller.realtime import enter_realtime
    from server.processes import die_with_parent
    from server.router import main as router_main

    die_with_parent()
    # before the session opens: its runtime's threads, started then, inherit it (the rig link's
    # supervision heartbeats pass through the router)
    enter_realtime("router", args.rt_priority)
    if args.dictionary and not args.rig:
        raise JumboError("router: --dictionary needs the rigs it serves (--rig, repeatable)")
    if bool(args.tls_cert) != bool(args.tls_key):
        raise JumboError("router: --tls-cert and --tls-key go together")
    return router_main(
        tuple(args.listen),
        args.dictionary,
        tuple(args.rig),
        args.console_user,
        (args.tls_cert, args.tls_key) if args.tls_cert else None,
    )


def cmd_secrets(args: argparse.Namespace, out: TextIO) -> int:
    """Every secret of a deployment across hosts or containers, in one folder (0700): the Zenoh
    identities, the TLS authority and router certificate, the command key, the session secret.
    Kept when they exist; each service is given only the files it needs (docker/compose.yaml)."""
    import os

    from controller.approval import ensure_key
    from controller.zenoh_access import ensure_install
    from server.up import secret_key_file
    from server.zenoh_tls import ensure_certs

    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    ids = ensure_install(folder / "zenoh", args.rig)
    certs = ensure_certs(folder / "tls", args.router_host)
    ensure_key(folder / "command.key")
    secret_key_file(folder)
    out.write(
        f"{folder}: zenoh/ ({', '.join(p.name for p in sorted(ids.folder.glob('*.cred')))}, "
        f"users.txt), tls/ ({certs.ca.name}, {certs.certificate.name}, "
        f"{certs.private_key.name}), command.key, secret.key\n"
    )
    return EXIT_OK


def cmd_certs(args: argparse.Namespace, out: TextIO) -> int:
    """A private authority and the router's certificate, for the rig link across hosts."""
    from server.zenoh_tls import make_certs

    certs = make_certs(Path(args.out), args.host)
    out.write(
        f"authority {certs.ca} (give it to the server and every controller: --tls-ca)\n"
        f"router certificate {certs.certificate}, key {certs.private_key} (mode 0600)\n"
    )
    return EXIT_OK


def _add_rt_priority(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--rt-priority",
        type=int,
        default=DEFAULT_RT_PRIORITY,
        help="SCHED_FIFO priority of its loop thread once started, 1-99, 0 = normal scheduling "
        "(default %(default)s; refused without CAP_SYS_NICE: it runs on, with a warning)",
    )


def _positive_seconds(text: str) -> float:
    v = float(text)
    if not 0 < v <= 5:
        raise argparse.ArgumentTypeError(f"{text}: expected seconds in (0, 5]")
    return v


def cmd_hub(args: argparse.Namespace, out: TextIO) -> int:
    """The CAN hub for a simulator in another process: python-can-remote over a virtual channel."""
    import runpy

    from server.processes import die_with_parent

    die_with_parent()
    import can_remote.server  # noqa: F401  (imported before the loop turns real-time)

    from controller.realtime import enter_realtime

    enter_realtime("hub", args.rt_priority)  # its client threads, started later, inherit it

    sys.argv = [
        "can_remote",
        "-i",
        "virtual",
        "-c",
        args.channel,
        "-H",
        args.host,
        "-p",
        str(args.port),
    ]
    runpy.run_module("can_remote", run_name="__main__")
    return EXIT_OK


def cmd_sim(args: argparse.Namespace, out: TextIO) -> int:
    """The simulated rig as its own process (the composition root's one other import of sim)."""
    from controller.realtime import enter_realtime
    from server.processes import die_with_parent
    from sim.service import SimConfig
    from sim.service import main as sim_main

    die_with_parent()

    return sim_main(
        SimConfig(
            plan=Path(args.plan),
            interface=args.can_interface,
            channel=args.can_channel,
            face=args.face,
            seed=args.seed,
            as_drilled=Path(args.as_drilled) if args.as_drilled else None,
            time_scale=args.time_scale,
            penetration_m_s=args.penetration,
            faults=Path(args.faults) if args.faults else None,
        ),
        lambda: enter_realtime("sim", args.rt_priority),
    )


def cmd_controller(args: argparse.Namespace, out: TextIO) -> int:
    from controller.can.bus import CanConfig
    from controller.link import ZenohConfig
    from controller.service import ServiceConfig
    from controller.service import main as controller_main
    from server.processes import die_with_parent

    die_with_parent()

    import os

    from controller.zenoh_access import peer_access, read_credentials

    user, password = os.environ.get("JUMBO_ZENOH_USER"), os.environ.get("JUMBO_ZENOH_PASSWORD")
    if args.zenoh_credentials:
        creds = read_credentials(Path(args.zenoh_credentials))
        user, password = creds.user, creds.password
    zc = ZenohConfig(
        mode=args.zenoh_mode,
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        lease_ms=args.lease_ms,
        dictionary_file=args.zenoh_dictionary,
        user=user,
        password=password,
        # with a dictionary, peers that connect are known identities: only the console may
        # command this rig, and nobody else's message passes (controller/zenoh_access.py)
        access_control=peer_access(args.rig_id, args.console_user)
        if args.zenoh_dictionary
        else None,
        tls_ca=args.tls_ca,
    )
    if args.listen and not args.zenoh_dictionary:
        print(
            "jumbo controller: WARNING: no --zenoh-dictionary: any session that reaches "
            f"{', '.join(args.listen)} may e-stop, pause or abort this rig and read it",
            file=sys.stderr,
            flush=True,
        )
    return controller_main(
        ServiceConfig(
            rig_id=args.rig_id,
            can=CanConfig(args.can_interface, args.can_channel),
            zenoh=zc,
            journal=Path(args.journal),
            time_scale=args.time_scale,
            supervision_timeout_s=args.supervision_timeout,
            rig_file=args.rig,
            rt_priority=args.rt_priority,
            feedback_timeout_s=args.feedback_timeout,
            link_jitter_s=args.link_jitter,
            follow_persist_s=args.follow_persist,
            command_key=Path(args.command_key) if args.command_key else None,
        )
    )


def cmd_urdf(args: argparse.Namespace, out: TextIO) -> int:
    from controller.urdf import to_urdf

    text = to_urdf(load_rig(args.rig))
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        out.write(text)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    rig_help = "rig file (default: the packaged AMV ZETA X)"
    p = argparse.ArgumentParser(prog="jumbo", description="Jumbo Console: drill jumbo control.")
    sub = p.add_subparsers(dest="command", required=True)
    plan = sub.add_parser("plan", help="drill plans").add_subparsers(
        dest="plan_command", required=True
    )
    check = plan.add_parser("check", help="check every hole for reachability by the boom's IK")
    check.add_argument("plan", help="plan file (JSON, CSV or IREDES XML)")
    check.add_argument("--survey", help="target survey placing the rig in the plan's frame")
    check.add_argument("--json", action="store_true", help="machine-readable output")
    check.add_argument("--rig", help=rig_help)
    check.set_defaults(func=cmd_plan_check)
    schema = plan.add_parser("schema", help="print the JSON Schema of a plan file")
    schema.set_defaults(func=cmd_plan_schema)
    conv = plan.add_parser("convert", help="convert a plan between JSON, CSV and IREDES")
    conv.add_argument("input")
    conv.add_argument("output")
    conv.add_argument("--to", choices=FORMATS, help="output format (default: from the extension)")
    conv.set_defaults(func=cmd_plan_convert)
    reg = sub.add_parser("register", help="register the rig to the plan frame from a target survey")
    reg.add_argument("survey")
    reg.add_argument("--json", action="store_true")
    reg.add_argument("--rig", help=rig_help)
    reg.add_argument(
        "--rms-tol", type=float, help="RMS residual tolerance, m (default 0.010 or the survey's)"
    )
    reg.set_defaults(func=cmd_register)
    rep = sub.add_parser("report", help="hole accuracy report: plan against as-drilled survey")
    rep.add_argument("--plan", required=True)
    rep.add_argument(
        "--as-drilled", required=True, help="as-drilled survey (JSON, CSV or IREDES DRPQual)"
    )
    rep.add_argument(
        "--survey", help="target survey, to bring a plan-frame plan into the rig frame"
    )
    rep.add_argument("--format", choices=("json", "csv", "html", "iredes"))
    rep.add_argument("-o", "--output", help="file to write (default: standard output)")
    rep.add_argument(
        "--tolerance",
        action="append",
        default=[],
        metavar="TYPE=M",
        help="collar tolerance for a hole type, e.g. contour=0.03 (repeatable)",
    )
    rep.add_argument("--rig", help=rig_help)
    rep.set_defaults(func=cmd_report)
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
    rnd.add_argument("--rig", help=rig_help)
    rnd.set_defaults(func=cmd_round)
    flt = sub.add_parser(
        "faults", help="the fault matrix in simulated time: every fault kind in every phase"
    )
    flt.add_argument("--plan", default=str(_PLANS / "traelen.json"), help="a rig-frame plan")
    flt.add_argument("--face", choices=("smooth", "rough"), default="smooth")
    flt.add_argument("--seed", type=int, default=1)
    flt.add_argument(
        "--only", action="append", default=[], metavar="SPEC", help="just these faults (repeatable)"
    )
    flt.add_argument("--json", action="store_true", help="one object with every row")
    flt.add_argument("--rig", help=rig_help)
    flt.set_defaults(func=cmd_faults)
    router = sub.add_parser("router", help="a Zenoh router for a fleet (instead of zenohd)")
    router.add_argument(
        "--listen", action="append", required=True, help="endpoint, e.g. tcp/127.0.0.1:7447"
    )
    router.add_argument(
        "--dictionary",
        help="file of user:password lines it accepts; with it, access control is on",
    )
    router.add_argument(
        "--rig",
        action="append",
        default=[],
        help="a rig it serves (repeatable): only rig-<id> may answer and publish for it",
    )
    router.add_argument("--console-user", default="console", help="the server's identity")
    router.add_argument("--tls-cert", help="certificate for tls/ listeners (jumbo certs)")
    router.add_argument("--tls-key", help="its private key")
    _add_rt_priority(router)
    router.set_defaults(func=cmd_router)
    certs = sub.add_parser(
        "certs", help="a private TLS authority and the router's certificate (rig link)"
    )
    certs.add_argument("out", help="folder to write ca.pem, router.pem, router.key to")
    certs.add_argument(
        "--host",
        action="append",
        required=True,
        help="a name or address the router is reached by (repeatable)",
    )
    certs.set_defaults(func=cmd_certs)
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
    hub = sub.add_parser(
        "hub", help="CAN hub for a simulator in another process (python-can-remote, loopback)"
    )
    hub.add_argument("--port", type=int, default=54700)
    hub.add_argument(
        "--host", default="127.0.0.1", help="bind address (loopback unless in a private network)"
    )
    hub.add_argument("--channel", default="jumbo")
    _add_rt_priority(hub)
    hub.set_defaults(func=cmd_hub)
    simp = sub.add_parser("sim", help="the simulated rig as a process on a CAN bus")
    simp.add_argument(
        "plan", help="plan in the rig frame (JSON): the rock face is built from its collars"
    )
    simp.add_argument("--can-interface", default="remote")
    simp.add_argument("--can-channel", default="ws://127.0.0.1:54700")
    simp.add_argument("--face", choices=("smooth", "rough"), default="smooth")
    simp.add_argument("--seed", type=int, default=1)
    simp.add_argument("--as-drilled", help="file the simulator keeps its as-drilled survey in")
    simp.add_argument("--time-scale", type=float, default=1.0)
    simp.add_argument(
        "--faults",
        help="JSON file of the machine's fault switches, read on change (sim/faultfile.py)",
    )
    simp.add_argument(
        "--penetration",
        type=float,
        help="rock drill penetration m/s (default from sim/params.toml: 0.05, hard gneiss)",
    )
    _add_rt_priority(simp)
    simp.set_defaults(func=cmd_sim)
    ctl = sub.add_parser(
        "controller", help="one rig's controller: CAN to the machine, Zenoh to the server"
    )
    ctl.add_argument(
        "--rig-id",
        default="r1",
        help="the rig's id in the key space jumbo/rig/<id>/... (default r1)",
    )
    ctl.add_argument(
        "--can-interface", default="socketcan", help="python-can interface (socketcan on a rig)"
    )
    ctl.add_argument(
        "--can-channel", default="can0", help="can0 on a rig; ws://127.0.0.1:PORT for a jumbo hub"
    )
    ctl.add_argument(
        "--zenoh-mode",
        choices=("peer", "client"),
        default="peer",
        help="peer (default) or client of a zenohd router",
    )
    ctl.add_argument(
        "--listen", action="append", default=[], help="Zenoh endpoint to listen on (repeatable)"
    )
    ctl.add_argument(
        "--connect", action="append", default=[], help="Zenoh endpoint to connect to (repeatable)"
    )
    ctl.add_argument(
        "--zenoh-dictionary",
        help="file of user:password lines the controller accepts (Zenoh user/password auth); "
        "with it, access control is on: only --console-user may command this rig",
    )
    ctl.add_argument(
        "--zenoh-credentials",
        help="file with this controller's own 'user:password' (for a router; default: "
        "JUMBO_ZENOH_USER and JUMBO_ZENOH_PASSWORD)",
    )
    ctl.add_argument(
        "--tls-ca", help="for tls/ endpoints: the authority the router's certificate is signed by"
    )
    ctl.add_argument(
        "--console-user",
        default="console",
        help="the Zenoh identity of the server, the one allowed to command (default console)",
    )
    ctl.add_argument(
        "--lease-ms",
        type=int,
        default=1000,
        help="Zenoh link lease: a dead peer is noticed within it",
    )
    ctl.add_argument(
        "--journal",
        default="var/controller.journal",
        help="append-only round journal (JSON lines, fsync per record)",
    )
    ctl.add_argument(
        "--supervision-timeout",
        type=float,
        default=None,
        help="seconds without a supervisor heartbeat before the round pauses (default: the rig file's [safety] supervision_timeout_s, 0.5)",
    )
    ctl.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="simulated time per real second (simulator only)",
    )
    ctl.add_argument("--rig", help=rig_help)
    ctl.add_argument(
        "--feedback-timeout",
        type=_positive_seconds,
        help="seconds without CAN feedback before a fault stop, instead of the rig file's "
        "(100 ms); for a simulated link only: jumbo up and jumbo round give their hub 0.25",
    )
    ctl.add_argument(
        "--link-jitter",
        type=_positive_seconds,
        help="seconds of CAN delivery jitter the safety monitor allows, instead of the rig "
        "file's (10 ms); for a simulated link only: jumbo up and jumbo round give their hub 0.25",
    )
    ctl.add_argument(
        "--follow-persist",
        type=float,
        help="seconds a small follow miss must last before it is a fault, instead of the rig "
        "file's (0); for a simulated link only: jumbo up and jumbo round give their hub 0.05",
    )
    ctl.add_argument(
        "--command-key",
        help="file with the key the server signs start, resume and reset with (hex, mode 0600; "
        "jumbo up makes <data>/command.key); without it those commands are taken unsigned",
    )
    _add_rt_priority(ctl)
    ctl.set_defaults(func=cmd_controller)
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
        type=float,
        help="simulated penetration rate m/s (default 0.05, hard gneiss; 0.5 drills a 5 m hole in 10 s)",
    )
    up.set_defaults(func=cmd_up)
    serve = sub.add_parser("serve", help="the server alone; settings from JUMBO_* variables")
    serve.set_defaults(func=cmd_serve)
    user = sub.add_parser("user", help="users of the console")
    usub = user.add_subparsers(dest="user_cmd", required=True)
    uadd = usub.add_parser("add", help="add a user; the password is read from stdin")
    uadd.add_argument("name")
    uadd.add_argument("--role", choices=("viewer", "operator", "admin"), required=True)
    uadd.add_argument("--data", help="data directory (default: JUMBO_DATA_DIR or var/up)")
    uadd.set_defaults(func=cmd_user_add)
    urdf = sub.add_parser("urdf", help="write the boom as URDF")
    urdf.add_argument("-o", "--output", help="file to write (default: standard output)")
    urdf.add_argument("--rig", help=rig_help)
    urdf.set_defaults(func=cmd_urdf)
    return p


def main(argv: list[str] | None = None, out: TextIO | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args, out or sys.stdout)
        return code
    except JumboError as exc:
        print(f"jumbo: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
