"""`jumbo plan check` and `jumbo urdf` as a user runs them: a real process, real files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import PLANS, ROOT


def jumbo(*args: str, cwd: Path = ROOT, module: str = "jumbo") -> subprocess.CompletedProcess[str]:
    """``python -m jumbo ARGS`` (or another package's ``-m``) as a user runs it."""
    return subprocess.run(
        [sys.executable, "-m", module, *args],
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
    assert lines[-2] == "7 of 7 holes reachable."
    # between the joints the round drills them from (the feed reserve's standoff), holes 2 and
    # 3 swapped move least (Held-Karp proves it)
    assert lines[-1] == (
        "drilling order (least move time, proven (Held-Karp)): 1 3 2 4 5 6 7; "
        "boom moves 27.2 s (plan order 28.4 s)"
    )
    row7 = next(ln for ln in lines if ln.startswith("7 "))
    assert row7.split()[:5] == ["7", "yes", "-0.4227", "0.2755", "1.5713"]  # 0.30 m farther back


@pytest.mark.parametrize("name", ["flekkefjord.json", "traelen.json"])
def test_plan_check_json(name: str) -> None:
    r = jumbo("plan", "check", str(PLANS / name), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["joint_names"][2] == "boom_telescope"
    for h in doc["holes"]:
        assert h["reachable"] is True and h["reason"] == "reachable"
        assert len(h["joints"]) == 6 and all(isinstance(v, float) for v in h["joints"])
        assert h["feeder_telescope_m"] == pytest.approx(0.60)  # 0.30 m clearance + reserve
        assert h["collar_error_m"] < 1e-4
    n = len(doc["holes"])  # a rig-frame plan: no registration, so nothing it cannot hold
    assert doc["summary"] == {"holes": n, "reachable": n, "cannot_hold": []}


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


def test_plan_check_with_survey_in_every_format() -> None:
    for name in ("face-demo.json", "face-demo.csv", "face-demo.xml"):
        r = jumbo(
            "plan",
            "check",
            str(PLANS / name),
            "--survey",
            str(PLANS / "face-demo-survey.json"),
            "--json",
        )
        assert r.returncode == 0, r.stderr
        doc = json.loads(r.stdout)
        reg = doc["registration"]
        assert len(reg["T_rig_plan"]) == 4 and reg["rms_m"] < 0.005
        assert {t["name"] for t in reg["targets"]} == {"R1", "R2", "R3", "F1", "F2", "F3", "F4"}
        assert 60 <= len(doc["holes"]) <= 120 and all(h["reachable"] for h in doc["holes"])
        sig = [h["registration_sigma_m"] for h in doc["holes"]]
        assert min(sig) > 0.003 and max(sig) < 0.05
        # live tolerance, before the round: 2σ of the registration beyond the type's tolerance
        flagged = [h["id"] for h in doc["holes"] if h["cannot_hold"]]
        assert flagged == doc["summary"]["cannot_hold"] and len(flagged) == 21
        assert all(
            (h["cannot_hold"] is not None) == (2 * h["registration_sigma_m"] > h["tolerance_m"])
            for h in doc["holes"]
        )


def test_plan_check_table_with_survey_shows_registration() -> None:
    r = jumbo(
        "plan",
        "check",
        str(PLANS / "face-demo.json"),
        "--survey",
        str(PLANS / "face-demo-survey.json"),
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("registration: RMS ")
    assert "reg 1σ mm" in r.stdout and "74 of 74 holes reachable." in r.stdout
    assert "53 of 74 holes holdable within their type's tolerance." in r.stdout
    assert r.stdout.count("└ cannot be held within its tolerance: the registration's") == 21


def test_plan_frame_plan_needs_a_survey() -> None:
    r = jumbo("plan", "check", str(PLANS / "face-demo.json"))
    assert r.returncode == 2 and "give --survey SURVEY" in r.stderr


def test_register_command(tmp_path: Path) -> None:
    r = jumbo("register", str(PLANS / "face-demo-survey.json"), "--json")
    assert r.returncode == 0
    assert json.loads(r.stdout)["rms_tolerance_m"] == 0.010
    bad = json.loads((PLANS / "face-demo-survey.json").read_text())
    bad["rig_targets"] = bad["rig_targets"][:2]
    f = tmp_path / "s.json"
    f.write_text(json.dumps(bad))
    r = jumbo("register", str(f))
    assert r.returncode == 2 and "rig_targets: 2 target(s); at least 3 needed" in r.stderr
    r = jumbo("register", str(PLANS / "face-demo-survey.json"), "--rms-tol", "0.0001")
    assert r.returncode == 2 and "exceeds the tolerance 0.0001 m" in r.stderr


@pytest.mark.parametrize(
    "fmt, ext, marker",
    [
        ("json", "json", '"mean_e"'),
        ("csv", "csv", "id,type,x1"),
        ("html", "html", "<!DOCTYPE html>"),
        ("iredes", "xml", "<DRPQual"),
    ],
)
def test_report_command(tmp_path: Path, fmt: str, ext: str, marker: str) -> None:
    out = tmp_path / f"report.{ext}"
    r = jumbo(
        "report",
        "--plan",
        str(PLANS / "traelen.json"),
        "--as-drilled",
        str(PLANS / "traelen-as-drilled.json"),
        "-o",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    assert marker in out.read_text()


def test_report_json_to_stdout_and_tolerance_flag() -> None:
    r = jumbo(
        "report",
        "--plan",
        str(PLANS / "traelen.json"),
        "--as-drilled",
        str(PLANS / "traelen-as-drilled.json"),
        "--tolerance",
        "undefined=0.2",
    )
    doc = json.loads(r.stdout)
    assert round(doc["holes"][0]["e"], 3) == 0.075 and round(doc["summary"]["mean_e"], 3) == 0.191
    assert doc["summary"]["within_tolerance"] == 5
    r = jumbo(
        "report",
        "--plan",
        str(PLANS / "traelen.json"),
        "--as-drilled",
        str(PLANS / "traelen-as-drilled.json"),
        "--tolerance",
        "wall=0.2",
    )
    assert r.returncode == 2 and "expected TYPE=METRES" in r.stderr


def test_plan_schema_and_convert(tmp_path: Path) -> None:
    r = jumbo("plan", "schema")
    assert json.loads(r.stdout)["title"] == "Jumbo Console drill plan"
    out = tmp_path / "t.xml"
    r = jumbo("plan", "convert", str(PLANS / "traelen.json"), str(out))
    assert r.returncode == 0 and "7 holes" in r.stdout
    back = tmp_path / "t.csv"
    assert jumbo("plan", "convert", str(out), str(back)).returncode == 0
    r = jumbo("plan", "check", str(back), "--json")
    assert [h["id"] for h in json.loads(r.stdout)["holes"]] == [str(i) for i in range(1, 8)]


def test_a_controller_that_anyone_could_command_refuses_to_start(tmp_path: Path) -> None:
    """Without a command key, listening without the identities' dictionary, or connecting out
    without credentials, the controller does not start: it names what is missing and exits 2,
    before it opens CAN or Zenoh. ``--insecure`` (a bench: loopback listeners only) starts it
    with a warning for each."""
    base = ["controller", "--can-interface", "virtual", "--can-channel", "refuse"]
    from controller.localhost import free_port

    base += ["--journal", str(tmp_path / "j"), "--listen", f"tcp/127.0.0.1:{free_port()}"]
    r = jumbo(*base, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "no --command-key" in r.stderr and "no --zenoh-dictionary" in r.stderr
    assert "--insecure" in r.stderr
    key = tmp_path / "command.key"
    key.write_text("00" * 32 + "\n")
    key.chmod(0o600)
    r = jumbo(*base, "--command-key", str(key), cwd=tmp_path)
    assert r.returncode == 2 and "no --command-key" not in r.stderr, r.stderr
    assert "no --zenoh-dictionary" in r.stderr
    # and on a rig, as `python -m controller`, the same check
    r = jumbo(*base, module="controller")
    assert r.returncode == 2 and "no --command-key" in r.stderr, r.stderr
    # connecting out without credentials is the same open door
    out = ["controller", "--can-interface", "virtual", "--can-channel", "refuse"]
    out += ["--journal", str(tmp_path / "j"), "--command-key", str(key)]
    r = jumbo(*out, "--zenoh-mode", "client", "--connect", "tcp/127.0.0.1:1", cwd=tmp_path)
    assert r.returncode == 2 and "no Zenoh credentials" in r.stderr, r.stderr
    # --insecure is for loopback only
    r = jumbo(*out, "--listen", "tcp/0.0.0.0:7447", "--insecure", cwd=tmp_path)
    assert r.returncode == 2 and "loopback only" in r.stderr, r.stderr
    # and on loopback it starts, saying what is open
    import time

    with (tmp_path / "insecure.log").open("w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "jumbo", *base, "--insecure"],
            cwd=ROOT,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    try:
        end = time.monotonic() + 60
        while "zenoh peer: listens on" not in (text := (tmp_path / "insecure.log").read_text()):
            assert proc.poll() is None and time.monotonic() < end, text
            time.sleep(0.2)
        assert text.count("WARNING (--insecure)") == 2, text
    finally:
        proc.terminate()
        proc.wait(30)
