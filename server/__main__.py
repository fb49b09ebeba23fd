"""``python -m server COMMAND``: this package's commands alone (:mod:`server.cli`)."""

import sys

from controller.commandline import run
from server.cli import add_commands

sys.exit(run("python -m server", [add_commands]))
