"""The controller's append-only journal: every round and hole transition, on disk before it is
published, so a controller killed at any moment comes back knowing which holes are done.

One JSON object per line, flushed and fsync'ed per record. A torn last line (killed mid-write)
is ignored on replay; anything else unreadable is an error naming the line.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controller.errors import JournalError
from controller.wire import EventKind

JOURNALED = (
    EventKind.ROUND_STARTED,
    EventKind.HOLE_STARTED,
    EventKind.HOLE_COLLARED,
    EventKind.HOLE_DRILLED,
    EventKind.HOLE_SKIPPED,
    EventKind.SCAN_DISTRUSTED,
    EventKind.ROUND_FINISHED,
    EventKind.ROUND_ABORTED,
)


@dataclass
class JournalState:
    """What replaying the journal says about the last round."""

    round_id: str | None = None
    holes: list[dict[str, Any]] = field(default_factory=list)
    drilled: list[str] = field(default_factory=list)
    skipped: list[dict[str, str]] = field(default_factory=list)
    in_progress: str | None = None
    finished: bool = True
    scan_trusted: bool = True
    """False once the round's face scan was found wrong (``scan_distrusted``): a restarted
    controller approaches none of its holes by it."""
    approvals_used: dict[str, float] = field(default_factory=dict)
    """Every approval nonce the controller accepted, with its expiry (``approval_used``
    records), in every round: a restart must still refuse their replay."""

    @property
    def active(self) -> bool:
        return self.round_id is not None and not self.finished


class Journal:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "a", encoding="utf-8")  # noqa: SIM115 (held open for the process's life)

    def append(self, record: dict[str, Any]) -> None:
        self._f.write(json.dumps(record, ensure_ascii=False, separators=(",", ":")) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()

    @staticmethod
    def replay(path: str | Path) -> JournalState:
        p = Path(path)
        st = JournalState()
        if not p.exists():
            return st
        lines = p.read_text(encoding="utf-8").split("\n")
        for n, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                if n >= len(lines) - 1:  # the torn tail of a killed write
                    break
                raise JournalError(f"{p}: line {n} is not a journal record") from None
            kind = rec.get("kind")
            if kind == "approval_used":
                st.approvals_used[str(rec["nonce"])] = float(rec["exp"])
            elif kind == EventKind.ROUND_STARTED:
                st = JournalState(
                    round_id=rec["round"],
                    holes=rec["holes"],
                    finished=False,
                    approvals_used=st.approvals_used,
                )
            elif kind == EventKind.HOLE_STARTED:
                st.in_progress = rec["hole"]
            elif kind == EventKind.HOLE_DRILLED:
                st.drilled.append(rec["hole"])
                st.in_progress = None
            elif kind == EventKind.HOLE_SKIPPED:
                st.skipped.append({"id": rec["hole"], "reason": rec["reason"]})
                st.in_progress = None
            elif kind == EventKind.SCAN_DISTRUSTED:
                st.scan_trusted = False
            elif kind in (EventKind.ROUND_FINISHED, EventKind.ROUND_ABORTED):
                st.finished = True
        return st
