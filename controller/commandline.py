"""What every package's commands share: exit codes, common options, and the dispatcher.

Each package adds its own commands with ``add_commands(sub)`` (``controller.cli``, ``sim.cli``,
``server.cli``, ``jumbo.cli``); :func:`run` builds a parser from some of them, runs the chosen
command and turns a :class:`JumboError` into its message and exit status 2. ``jumbo`` has them
all; ``python -m controller`` (a rig install) has only the controller's.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any, TextIO

from controller.errors import JumboError
from controller.rt_priority import DEFAULT_PRIORITY as DEFAULT_RT_PRIORITY

EXIT_OK = 0
EXIT_UNREACHABLE = 1
"""Some hole is not reachable (``plan check``), a round did not finish, a fault row failed."""
EXIT_BAD_INPUT = 2
"""Bad input: the message names the file and the field."""

RIG_HELP = "rig file (default: the packaged AMV ZETA X)"

Subparsers = Any  # argparse's _SubParsersAction, private in typeshed
AddCommands = Callable[[Subparsers], None]


def add_rt_priority(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--rt-priority",
        type=int,
        default=DEFAULT_RT_PRIORITY,
        help="SCHED_FIFO priority of its loop thread once started, 1-99, 0 = normal scheduling "
        "(default %(default)s; refused without CAP_SYS_NICE: it runs on, with a warning)",
    )


def add_sequence_options(p: argparse.ArgumentParser) -> None:
    """``--sequence`` and ``--precedence`` (controller/sequencing.py)."""
    p.add_argument(
        "--sequence",
        choices=("plan", "optimal"),
        default="optimal",
        help="drilling order: the plan's, or the least boom move time under the precedences "
        "(default %(default)s)",
    )
    p.add_argument(
        "--precedence",
        default=None,
        help="hole types by rank, drilled rank by rank: types separated by ',', ranks by ';' "
        '(default "cut,relief;stoping,undefined;contour,lifter")',
    )


def precedence(args: argparse.Namespace) -> dict[str, int]:
    """The ``--precedence`` ranks (a bad one: :class:`JumboError` naming it)."""
    from controller.sequencing import DEFAULT_RANKS, parse_ranks

    if args.precedence is None:
        return dict(DEFAULT_RANKS)
    try:
        return parse_ranks(args.precedence)
    except ValueError as exc:
        raise JumboError(f"--precedence {args.precedence!r}: {exc}") from None


def positive_seconds(text: str) -> float:
    v = float(text)
    if not 0 < v <= 5:
        raise argparse.ArgumentTypeError(f"{text}: expected seconds in (0, 5]")
    return v


def penetration_m_s(text: str) -> float:
    """A rock drill's penetration rate: m/s, above 0 and at most 2 (a 5 m hole in 2.5 s)."""
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not 0 < v <= 2:  # NaN too
        raise argparse.ArgumentTypeError(f"{text}: expected a penetration rate in m/s, (0, 2]")
    return v


def build_parser(prog: str, adders: Sequence[AddCommands]) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="Jumbo Console: drill jumbo control.")
    sub = p.add_subparsers(dest="command", required=True)
    for add in adders:
        add(sub)
    return p


def run(
    prog: str,
    adders: Sequence[AddCommands],
    argv: list[str] | None = None,
    out: TextIO | None = None,
) -> int:
    args = build_parser(prog, adders).parse_args(argv)
    try:
        code: int = args.func(args, out or sys.stdout)
        return code
    except JumboError as exc:
        print(f"jumbo: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


class SignalStop:
    """Set from a signal handler: a plain attribute, no lock. (``threading.Event.set`` takes a
    lock; a second signal arriving inside it would wait for that lock forever.)"""

    def __init__(self) -> None:
        self.flag = False

    def is_set(self) -> bool:
        return self.flag

    def set(self) -> None:
        self.flag = True


def stop_on_signals() -> SignalStop:
    """The flag a rig-side process's loop polls: set by SIGTERM or SIGINT, nothing else."""
    stop = SignalStop()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    return stop
