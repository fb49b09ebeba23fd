"""``python -m controller COMMAND``: this package's commands alone (:mod:`controller.cli`)."""

import sys

from controller.cli import add_commands
from controller.commandline import run

sys.exit(run("python -m controller", [add_commands]))
