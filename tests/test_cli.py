"""`jumbo plan check` and `jumbo urdf` as a user runs them: a real process, real files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import PLANS, ROOT


def jumbo(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_plan_check_table_for_traelen() -> None:
    r = jumbo("plan", "check", str(PLANS / "traelen.json"))
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "7 holes, rig AMV ZETA X, nominal standoff 4.25 m" in lines[0]
    assert lines[-1] == "7 of 7 holes reachable."
    row7 = next(ln for ln in lines if ln.startswith("7 "))
    assert row7.split()[:5] == ["7", "yes", "-0.4067", "0.2624", "1.8453"]


@pytest.mark.parametrize("name", ["flekkefjord.json", "traelen.json"])
def test_plan_check_json(name: str) -> None:
    r = jumbo("plan", "check", str(PLANS / name), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["joint_names"][2] == "boom_telescope"
    for h in doc["holes"]:
        assert h["reachable"] is True and h["reason"] == "reachable"
        assert len(h["joints"]) == 6 and all(isinstance(v, float) for v in h["joints"])
        assert h["feeder_telescope_m"] == pytest.approx(0.30)
        assert h["collar_error_m"] < 1e-4
    assert doc["summary"] == {"holes": len(doc["holes"]), "reachable": len(doc["holes"])}


def test_unreachable_hole_exit_1_with_reason(tmp_path: Path) -> None:
    plan = {
        "holes": [
            {"id": "A", "collar": [11, 0.5, 2], "toe": [15, 0.5, 2]},
            {"id": "far", "collar": [17, 0.5, 2], "toe": [21, 0.5, 2]},
        ]
    }
    f = tmp_path / "p.json"
    f.write_text(json.dumps(plan))
    r = jumbo("plan", "check", str(f))
    assert r.returncode == 1
    assert "└ boom_telescope" in r.stdout and "1 of 2 holes reachable." in r.stdout
    doc = json.loads(jumbo("plan", "check", str(f), "--json").stdout)
    assert [h["reachable"] for h in doc["holes"]] == [True, False]
    assert "above its limit 2.500 m" in doc["holes"][1]["reason"]


@pytest.mark.parametrize(
    "hole, message",
    [
        (
            {"id": "n", "collar": [11, "NaN", 2], "toe": [15, 0.5, 2]},
            "hole n: collar.y: Input should be a valid number",
        ),
        (
            {"id": "z", "collar": [11, 0.5, 2], "toe": [11, 0.5, 2]},
            "hole z: toe: toe is 0.000 m from the collar: a zero-length hole",
        ),
        (
            {"id": "b", "collar": [11, 0.5, 2], "toe": [7, 0.5, 2]},
            "hole b: toe: toe is behind the collar",
        ),
    ],
)
def test_bad_hole_is_a_message_not_a_traceback(tmp_path: Path, hole: dict, message: str) -> None:
    f = tmp_path / "bad.json"
    f.write_text(json.dumps({"holes": [hole]}))
    r = jumbo("plan", "check", str(f))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert f"{f}: 1 problem(s)" in r.stderr and message in r.stderr
    assert r.stdout == ""


def test_nan_literal_in_json(tmp_path: Path) -> None:
    f = tmp_path / "nan.json"
    f.write_text('{"holes": [{"id": "1", "collar": [11, NaN, 2], "toe": [15, 0.5, 2]}]}')
    r = jumbo("plan", "check", str(f))
    assert r.returncode == 2 and "hole 1: collar.y: Input should be a finite number" in r.stderr


def test_broken_rig_file(tmp_path: Path) -> None:
    f = tmp_path / "rig.toml"
    f.write_text("schema_version = 1\n")
    r = jumbo("plan", "check", str(PLANS / "traelen.json"), "--rig", str(f))
    assert r.returncode == 2 and f"{f}: home: Field required" in r.stderr


def test_urdf_to_file(tmp_path: Path) -> None:
    out = tmp_path / "zeta.urdf"
    r = jumbo("urdf", "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert out.read_text().startswith('<?xml version="1.0"?>\n<robot name="amv_zeta_x">')


def test_console_script_is_installed() -> None:
    exe = Path(sys.executable).with_name("jumbo")
    r = subprocess.run(
        [str(exe), "plan", "check", str(PLANS / "flekkefjord.json")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and "4 of 4 holes reachable." in r.stdout
