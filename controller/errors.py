"""The whole exception tree of the controller (and so of every package: the server, the simulator
and ``jumbo`` raise these or subclass :class:`JumboError` next to their use): every error a user
can cause names its input and what was expected. The command line turns any ``JumboError`` into
its message and exit status 2 (:mod:`controller.commandline`)."""

from __future__ import annotations

from dataclasses import dataclass


class JumboError(Exception):
    """Root of every error this package raises on purpose."""


class RigFileError(JumboError, ValueError):
    """A rig description file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an input: where (``hole`` id or ``None``), which ``field``, what."""

    hole: str | None
    field: str
    message: str

    def __str__(self) -> str:
        where = f"hole {self.hole}: " if self.hole is not None else ""
        return f"{where}{self.field}: {self.message}"


class InputError(JumboError, ValueError):
    """An input file refused as a whole; ``problems`` lists every reason at once."""

    def __init__(self, source: str, problems: list[Problem]) -> None:
        self.source = source
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{source}: {len(self.problems)} problem(s):\n{lines}")

    def __reduce__(self) -> tuple[type[InputError], tuple[str, list[Problem]]]:
        """Picklable as itself (the server parses uploads in worker processes)."""
        return (type(self), (self.source, self.problems))


class PlanError(InputError):
    """A drill plan (or as-drilled survey) that was refused."""


class SurveyError(InputError):
    """A target survey that cannot give a trustworthy registration."""


class SchemaError(JumboError, ValueError):
    """A message on the rig link that does not parse as its model and version
    (:mod:`controller.wire`)."""


class CanCodecError(JumboError):
    """A frame that cannot be encoded or decoded under the DBC contract (:mod:`controller.can`)."""


class TrajectoryError(JumboError):
    """A move that cannot be planned, or a sample that breaks a joint limit."""


class JournalError(JumboError):
    """A journal line that is not a record (a torn last line is not an error)."""


class RoundError(JumboError, ValueError):
    """A round the sequencer cannot start: one already running, or no hole (the command
    handler refuses both before it asks; this is the sequencer's own guard)."""


class CalibrationError(JumboError, ValueError):
    """Calibration data that cannot determine the boom's parameters (too few or too alike
    poses, a bad measurement file), with the reason."""
