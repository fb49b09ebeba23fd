"""The console's copy of the wire's names (``web/wire.js``) is what the Python definitions
generate, and the console's pages take their statuses and phases from it."""

from __future__ import annotations

import re

from server.webwire import wire_js
from tests.conftest import ROOT

WEB = ROOT / "web"


def test_web_wire_js_is_generated_from_the_python_definitions() -> None:
    assert (WEB / "wire.js").read_text() == wire_js(), (
        "web/wire.js is stale: python -m server.webwire > web/wire.js"
    )


def test_no_page_spells_a_round_status_or_phase_list_by_hand() -> None:
    """A list of two or more statuses or phases written out in a page is a copy that drifts;
    the pages import them from wire.js instead."""
    statuses = "running|paused|fault|estop|finished|aborted|approved|checked|created"
    phases = "IDLE|RETRACT|MOVE|APPROACH|COLLAR|DRILL|RETRACT_DRILL|PAUSED|ESTOP|FAULT|DONE|ABORTED"
    listed = re.compile(rf'\[\s*"(?:{statuses}|{phases})"\s*,\s*"(?:{statuses}|{phases})"')
    for js in sorted(WEB.rglob("*.js")):
        if js.name == "wire.js":
            continue
        hits = listed.findall(js.read_text())
        assert not hits, f"{js.relative_to(ROOT)}: {hits}"
