"""The ``jumbo`` command line.

    jumbo plan check PLAN [--json] [--rig RIG]   reachability of every hole
    jumbo urdf [-o FILE] [--rig RIG]              the boom as URDF

Exit status: 0 done (every hole reachable, for ``plan check``), 1 some hole not reachable,
2 bad input (the message names the file and the field).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import TextIO

from controller.errors import JumboError
from controller.model import RigModel, load_rig
from controller.plans import load_plan
from controller.reach import HoleReach, check_holes

EXIT_OK = 0
EXIT_UNREACHABLE = 1
EXIT_BAD_INPUT = 2


def _print_check_table(
    plan_path: str, rig: RigModel, results: list[HoleReach], out: TextIO
) -> None:
    n_ok = sum(r.reachable for r in results)
    out.write(
        f"{plan_path}: {len(results)} holes, rig {rig.name}, nominal standoff "
        f"{rig.standoff_m:.2f} m\n"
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
    out.write(
        f"{head[0]:<8}{head[1]:<6}"
        + "".join(f"{h:>9}" for h in head[2:9])
        + f"{head[9]:>6}{head[10]:>11}{head[11]:>11}\n"
    )
    for r in results:
        q = "".join(f"{v:>9.4f}" for v in r.joints)
        out.write(
            f"{r.id:<8}{'yes' if r.reachable else 'NO':<6}{q}{r.feeder_telescope_m:>9.3f}"
            f"{r.iterations:>6}{r.collar_error_m * 1e3:>11.4f}{r.axis_error_rad * 1e6:>11.3f}\n"
        )
        if not r.reachable:
            out.write(f"        └ {r.reason}\n")
    out.write(f"{n_ok} of {len(results)} holes reachable.\n")


def cmd_plan_check(args: argparse.Namespace, out: TextIO) -> int:
    rig = load_rig(args.rig)
    plan = load_plan(args.plan)
    if plan.frame != "rig":
        raise JumboError(
            f"{args.plan}: frame is '{plan.frame}'; a survey to register it into the "
            "rig frame is needed (not yet supported)"
        )
    results = check_holes(rig, [h.id for h in plan.holes], plan.collars_m(), plan.toes_m())
    if args.json:
        doc = {
            "plan": str(args.plan),
            "rig": rig.name,
            "joint_names": list(rig.joint_names),
            "holes": [asdict(r) | {"joints": list(r.joints)} for r in results],
            "summary": {"holes": len(results), "reachable": sum(r.reachable for r in results)},
        }
        out.write(json.dumps(doc, indent=2) + "\n")
    else:
        _print_check_table(str(args.plan), rig, results, out)
    return EXIT_OK if all(r.reachable for r in results) else EXIT_UNREACHABLE


def cmd_urdf(args: argparse.Namespace, out: TextIO) -> int:
    from controller.urdf import to_urdf

    text = to_urdf(load_rig(args.rig))
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        out.write(text)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jumbo", description="Jumbo Console: drill jumbo control.")
    sub = p.add_subparsers(dest="command", required=True)
    plan = sub.add_parser("plan", help="drill plans").add_subparsers(
        dest="plan_command", required=True
    )
    check = plan.add_parser("check", help="check every hole for reachability by the boom's IK")
    check.add_argument("plan", help="plan file (JSON, rig frame)")
    check.add_argument("--json", action="store_true", help="machine-readable output")
    check.add_argument("--rig", help="rig file (default: the packaged AMV ZETA X)")
    check.set_defaults(func=cmd_plan_check)
    urdf = sub.add_parser("urdf", help="write the boom as URDF")
    urdf.add_argument("-o", "--output", help="file to write (default: standard output)")
    urdf.add_argument("--rig", help="rig file (default: the packaged AMV ZETA X)")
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
