"""The controller's commands: plans, registration, reports, the controller process, URDF.

    jumbo plan check PLAN [--survey SURVEY] [--json] [--rig RIG]   reachability of every hole
    jumbo plan schema                                               JSON Schema of a plan file
    jumbo plan convert IN OUT [--to json|csv|iredes]                between plan formats
    jumbo register SURVEY [--json] [--rig RIG] [--rms-tol M]        T_rig_plan from a target survey
    jumbo report --plan PLAN --as-drilled FILE [--survey SURVEY]
                 [--format json|csv|html|iredes] [-o FILE] [--tolerance TYPE=M ...]
    jumbo controller [--rig-id ID] [--can-interface I] [--can-channel C] ...   one rig's controller
    jumbo urdf [-o FILE] [--rig RIG]                                the boom as URDF

On a rig, without the server or the simulator installed: ``python -m controller controller ...``.
Exit status (:mod:`controller.commandline`): 0 done, 1 some hole not reachable, 2 bad input.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from controller.commandline import (
    EXIT_OK,
    EXIT_UNREACHABLE,
    RIG_HELP,
    Subparsers,
    add_rt_priority,
    add_sequence_options,
    penetration_m_s,
    positive_seconds,
    precedence,
)
from controller.errors import JumboError
from controller.plans import FORMATS, Format, HoleType, Plan, dump_plan, load_plan, plan_json_schema
from controller.reach import HoleReach, check_holes, feed_reserve_m
from controller.report_render import ReportFormat
from controller.rig_model import RigModel, load_rig
from controller.sequencing import describe, sequence_plan
from controller.survey import Registration, load_survey, plan_to_rig, register
from controller.tolerance import DEFAULT_TOLERANCES_M, cannot_hold


def registration(survey_path: str, rig: RigModel, rms_tol: float | None = None) -> Registration:
    return register(load_survey(survey_path), rig, survey_path, rms_tol)


def print_registration(reg: Registration, out: TextIO) -> None:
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
    plan_path: str,
    rig: RigModel,
    results: list[HoleReach],
    sigma_m: np.ndarray | None,
    held: list[str | None],
    out: TextIO,
) -> None:
    n_ok = sum(r.reachable for r in results)
    out.write(
        f"{plan_path}: {len(results)} holes, rig {rig.name}, nominal standoff {rig.standoff_m:.2f} m"
        f" (drilled from {feed_reserve_m(rig):.2f} m farther back, the feed reserve)\n"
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
        if held[i]:
            out.write(f"        └ cannot be held within its tolerance: {held[i]}\n")
    out.write(f"{n_ok} of {len(results)} holes reachable.\n")
    if sigma_m is not None:
        n_held = sum(w is None for w in held)
        out.write(f"{n_held} of {len(results)} holes holdable within their type's tolerance.\n")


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
        reg = registration(args.survey, rig)
        sigma = reg.point_sigma_m(plan.collars_m())
        plan = plan_to_rig(plan, reg)
    elif plan.frame != "rig":
        raise JumboError(
            f"{args.plan}: the plan is in the plan (site) frame; give --survey SURVEY to place the rig in it"
        )
    results = check_holes(  # from where the round drills them: the feed reserve's standoff
        rig,
        [h.id for h in plan.holes],
        plan.collars_m(),
        plan.toes_m(),
        reserve_m=feed_reserve_m(rig),
    )
    tol = [DEFAULT_TOLERANCES_M[h.type] for h in plan.holes]
    held: list[str | None] = (
        [None] * len(tol)
        if sigma is None
        else [cannot_hold(t, float(s)) for t, s in zip(tol, sigma, strict=True)]
    )
    seq = sequence_plan(rig, plan, args.sequence, precedence(args))
    if args.json:
        holes = []
        for i, r in enumerate(results):
            d: dict[str, Any] = asdict(r) | {"joints": list(r.joints)}
            d["tolerance_m"] = tol[i]
            if sigma is not None:
                d["registration_sigma_m"] = float(sigma[i])
                d["cannot_hold"] = held[i]
            holes.append(d)
        doc: dict[str, Any] = {
            "plan": str(args.plan),
            "rig": rig.name,
            "joint_names": list(rig.joint_names),
            "holes": holes,
            "summary": {
                "holes": len(results),
                "reachable": sum(r.reachable for r in results),
                "cannot_hold": [h.id for h, w in zip(plan.holes, held, strict=True) if w],
            },
            "sequence": {
                "method": seq.method,
                "order": seq.ids,
                "move_s": seq.move_s,
                "plan_order_move_s": seq.plan_order_move_s,
            },
        }
        if reg is not None:
            doc["registration"] = reg.to_json()
        out.write(json.dumps(doc, indent=2, ensure_ascii=False) + "\n")
    else:
        if reg is not None:
            print_registration(reg, out)
        _print_check_table(str(args.plan), rig, results, sigma, held, out)
        out.write(describe(seq) + "\n")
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
    reg = registration(args.survey, load_rig(args.rig), args.rms_tol)
    if args.json:
        out.write(json.dumps(reg.to_json(), indent=2, ensure_ascii=False) + "\n")
    else:
        print_registration(reg, out)
    return EXIT_OK


def tolerances(items: list[str]) -> dict[HoleType, float]:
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


REPORT_EXT: dict[str, ReportFormat] = {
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
        plan = plan_to_rig(plan, registration(args.survey, load_rig(args.rig)))
    fmt: ReportFormat = args.format or REPORT_EXT.get(
        Path(args.output or "").suffix.lower(), "json"
    )
    text = render_report(build_report(plan, drilled, tolerances(args.tolerance)), fmt)
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        out.write(text)
    return EXIT_OK


def insecure_reasons(args: argparse.Namespace, has_credentials: bool) -> list[str]:
    """What would let someone other than the console command this rig: no command key (start,
    resume and reset taken unsigned); listening with no dictionary (any session that reaches
    the port may e-stop, pause, abort and read the rig); connecting out with no credentials
    (only a router without access control takes that, and then anyone on it may)."""
    out = []
    if not args.command_key:
        out.append("no --command-key: start, resume and reset would be taken unsigned")
    if args.listen and not args.zenoh_dictionary:
        out.append(
            f"no --zenoh-dictionary: any session that reaches {', '.join(args.listen)} could "
            "e-stop, pause or abort this rig and read it"
        )
    if args.connect and not has_credentials:
        out.append(
            f"no Zenoh credentials for {', '.join(args.connect)} (--zenoh-credentials or "
            "JUMBO_ZENOH_USER/PASSWORD): only a router without access control takes that, and "
            "then any session on it could command this rig"
        )
    return out


def _on_loopback(endpoint: str) -> bool:
    """``tcp/127.0.0.1:7447``, ``tls/[::1]:7447``, ``udp/localhost:7447``: loopback only."""
    host = endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
    try:
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:  # a name other than localhost
        return False


def cmd_controller(args: argparse.Namespace, out: TextIO) -> int:
    from controller.can.bus import CanConfig
    from controller.child import die_with_parent
    from controller.link import ZenohConfig
    from controller.node import NodeConfig
    from controller.node import main as controller_main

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
    open_doors = insecure_reasons(args, bool(user and password))
    if args.insecure and not all(_on_loopback(e) for e in args.listen):
        raise JumboError(
            "controller: --insecure listens on loopback only (a test bench); "
            f"{', '.join(e for e in args.listen if not _on_loopback(e))} is not"
        )
    if open_doors and not args.insecure:
        raise JumboError(
            "controller: "
            + "; ".join(open_doors)
            + ". Give what is missing (jumbo up and jumbo secrets make both), or --insecure "
            "for a bench on loopback"
        )
    for why in open_doors:
        print(f"jumbo controller: WARNING (--insecure): {why}", file=sys.stderr, flush=True)
    return controller_main(
        NodeConfig(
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
            paper_faithful=args.paper_faithful,
            expected_penetration_m_s=args.expected_penetration,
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


def add_commands(sub: Subparsers) -> None:
    plan = sub.add_parser("plan", help="drill plans").add_subparsers(
        dest="plan_command", required=True
    )
    check = plan.add_parser("check", help="check every hole for reachability by the boom's IK")
    check.add_argument("plan", help="plan file (JSON, CSV or IREDES XML)")
    check.add_argument("--survey", help="target survey placing the rig in the plan's frame")
    check.add_argument("--json", action="store_true", help="machine-readable output")
    check.add_argument("--rig", help=RIG_HELP)
    add_sequence_options(check)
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
    reg.add_argument("--rig", help=RIG_HELP)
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
    rep.add_argument("--rig", help=RIG_HELP)
    rep.set_defaults(func=cmd_report)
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
    ctl.add_argument("--rig", help=RIG_HELP)
    ctl.add_argument(
        "--expected-penetration",
        type=penetration_m_s,
        help="the rock's penetration rate (m/s) the round time is predicted with until holes "
        "are drilled, instead of the rig file's expected_penetration_m_s: the site's rock",
    )
    ctl.add_argument(
        "--feedback-timeout",
        type=positive_seconds,
        help="seconds without CAN feedback before a fault stop, instead of the rig file's "
        "(100 ms); for a simulated link only: jumbo up and jumbo round give their hub 0.25",
    )
    ctl.add_argument(
        "--link-jitter",
        type=positive_seconds,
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
        "--paper-faithful",
        action="store_true",
        help="run the paper's strictly sequential Algorithm 1: every phase waits for the one "
        "before, plain feed-forward (a baseline to measure the overlapped phases against)",
    )
    ctl.add_argument(
        "--command-key",
        help="file with the key the server signs start, resume and reset with (hex, mode 0600; "
        "jumbo up makes <data>/command.key); without it the controller starts only with --insecure",
    )
    ctl.add_argument(
        "--insecure",
        action="store_true",
        help="start without --command-key, listening without --zenoh-dictionary or connecting "
        "without credentials (a test bench; --listen on loopback only); refused otherwise",
    )
    add_rt_priority(ctl)
    ctl.set_defaults(func=cmd_controller)
    urdf = sub.add_parser("urdf", help="write the boom as URDF")
    urdf.add_argument("-o", "--output", help="file to write (default: standard output)")
    urdf.add_argument("--rig", help=RIG_HELP)
    urdf.set_defaults(func=cmd_urdf)


if __name__ == "__main__":  # ``python -m controller.cli``, as ``python -m controller``
    from controller.commandline import run

    sys.exit(run("python -m controller", [add_commands]))
