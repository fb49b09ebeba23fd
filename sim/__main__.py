"""``python -m sim COMMAND``: this package's commands alone (:mod:`sim.cli`)."""

import sys

from controller.commandline import run
from sim.cli import add_commands

sys.exit(run("python -m sim", [add_commands]))
