"""The simulated machine's fault file (sim/faultfile.py): exactly the named switches, bad files
refused with the file named, changes seen by the polling watch."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from sim.faultfile import FaultFileWatch, read_faults
from sim.rig import Faults


def _write(path: Path, text: str) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def test_absent_or_empty_file_is_no_fault(tmp_path: Path) -> None:
    f = tmp_path / "faults.json"
    assert read_faults(f) == Faults()
    f.write_text("  \n")
    assert read_faults(f) == Faults()


def test_named_switches_only(tmp_path: Path) -> None:
    f = tmp_path / "faults.json"
    f.write_text('{"estop": true, "stuck_valves": {"2": -4000}}')
    assert read_faults(f) == Faults(estop=True, stuck_valves={2: -4000.0})


@pytest.mark.parametrize(
    "text, what",
    [
        ('{"estop": tru', "Expecting value"),
        ('{"frozen": true}', "frozen"),
        ('{"estop": "maybe"}', "estop"),
        ('{"stuck_valves": {"9": 100}}', "joint 9"),
        ('{"stuck_valves": {"1": 20000}}', "valve 20000"),
        ("[1, 2]", "FaultSwitches"),
    ],
)
def test_a_bad_file_is_refused_naming_it(tmp_path: Path, text: str, what: str) -> None:
    f = tmp_path / "faults.json"
    f.write_text(text)
    with pytest.raises(ValueError, match=r"faults\.json: not a fault file") as exc:
        read_faults(f)
    assert what in str(exc.value)


def test_the_watch_reads_each_change_once(tmp_path: Path) -> None:
    f = tmp_path / "faults.json"
    w = FaultFileWatch(f, every=2)
    assert w.poll() is None  # not its step
    assert w.poll() == Faults()  # first look: absent = no fault
    assert [w.poll(), w.poll()] == [None, None]  # unchanged
    _write(f, '{"frozen_sensors": true}')
    assert [w.poll(), w.poll()] == [None, Faults(frozen_sensors=True)]
    _write(f, "{}")
    assert [w.poll(), w.poll()] == [None, Faults()]
