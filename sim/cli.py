"""The simulator's commands: the simulated rig and its CAN hub, as processes.

    jumbo hub [--port N] [--host H] [--channel C]      CAN hub (python-can-remote, loopback)
    jumbo sim PLAN [--can-channel C] [--face smooth|rough] [--seed N] ...   the simulated rig

Also ``python -m sim hub|sim ...``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

from controller.commandline import EXIT_OK, Subparsers, add_rt_priority


def cmd_hub(args: argparse.Namespace, out: TextIO) -> int:
    """The CAN hub for a simulator in another process (sim/hub.py)."""
    from controller.child import die_with_parent

    die_with_parent()
    from controller.rt_priority import enter_realtime
    from sim.hub import serve  # python-can-remote imported before the loop turns real-time

    enter_realtime("hub", args.rt_priority)  # its client threads, started later, inherit it
    serve(args.host, args.port, args.channel)
    return EXIT_OK


def cmd_sim(args: argparse.Namespace, out: TextIO) -> int:
    """The simulated rig as its own process (the composition root's one other import of sim)."""
    from controller.child import die_with_parent
    from controller.rt_priority import enter_realtime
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
            true_rig_seed=true_rig_seed(args),
            face_scan=Path(args.face_scan) if args.face_scan else None,
            total_station=args.total_station,
        ),
        lambda: enter_realtime("sim", args.rt_priority),
    )


def add_true_rig_options(p: argparse.ArgumentParser) -> None:
    """``--true-rig-seed N`` and ``--ideal-rig``: which simulated machine as built."""
    p.add_argument(
        "--true-rig-seed",
        type=int,
        default=1,
        help="which machine as built: its axes, encoder zeros and telescope scale off the rig "
        "file's drawing by a seeded draw of sim/params.toml [true_rig] (default 1)",
    )
    p.add_argument(
        "--ideal-rig",
        action="store_true",
        help="a machine exactly as the rig file draws it (no build errors; droop still there)",
    )


def true_rig_seed(args: argparse.Namespace) -> int | None:
    return None if args.ideal_rig else int(args.true_rig_seed)


def add_commands(sub: Subparsers) -> None:
    hub = sub.add_parser(
        "hub", help="CAN hub for a simulator in another process (python-can-remote, loopback)"
    )
    hub.add_argument("--port", type=int, default=54700)
    hub.add_argument(
        "--host", default="127.0.0.1", help="bind address (loopback unless in a private network)"
    )
    hub.add_argument("--channel", default="jumbo")
    add_rt_priority(hub)
    hub.set_defaults(func=cmd_hub)
    simp = sub.add_parser("sim", help="the simulated rig as a process on a CAN bus")
    simp.add_argument(
        "plan", help="plan in the rig frame (JSON): the rock face is built from its collars"
    )
    simp.add_argument("--can-interface", default="remote")
    simp.add_argument("--can-channel", default="ws://127.0.0.1:54700")
    simp.add_argument("--face", choices=("smooth", "rough"), default="smooth")
    simp.add_argument("--seed", type=int, default=1)
    add_true_rig_options(simp)
    simp.add_argument("--as-drilled", help="file the simulator keeps its as-drilled survey in")
    simp.add_argument(
        "--face-scan",
        metavar="FILE",
        help="the survey scanner's point cloud of the face, written once at start (PLY, rig frame)",
    )
    simp.add_argument(
        "--total-station",
        metavar="ENDPOINT",
        help="a simulated total station answering on this loopback Zenoh endpoint "
        "(tcp/127.0.0.1:PORT), for jumbo calibrate --processes (sim/station.py)",
    )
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
    add_rt_priority(simp)
    simp.set_defaults(func=cmd_sim)


if __name__ == "__main__":  # ``python -m sim.cli``, as ``python -m sim``
    from controller.commandline import run

    sys.exit(run("python -m sim", [add_commands]))
