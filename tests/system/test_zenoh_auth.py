"""Zenoh user/password authentication on the rig link: a controller started with a dictionary
of accepted users is invisible (no liveliness, no commands) to a session without valid
credentials, and works as usual for one with them."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from controller.link import ZenohConfig
from controller.localhost import free_port, wait_port
from server.link import RigHub

ROOT = Path(__file__).resolve().parents[2]


def _hub(endpoint: str, **creds: str) -> RigHub:
    return RigHub(("r1",), ZenohConfig(connect=(endpoint,), **creds), lambda ev: None)


def test_the_rig_link_refuses_a_session_without_the_password(tmp_path: Path) -> None:
    users = tmp_path / "zenoh-users.txt"
    users.write_text("console:a-long-zenoh-secret\n")
    os.chmod(users, 0o600)
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "jumbo", "controller", "--can-interface", "virtual"]
        + ["--can-channel", "auth-test", "--listen", f"tcp/127.0.0.1:{port}"]
        + ["--journal", str(tmp_path / "j"), "--zenoh-dictionary", str(users)]
        + ["--insecure"],  # no command key: this test is the Zenoh login alone
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    endpoint = f"tcp/127.0.0.1:{port}"
    try:
        assert wait_port(port, 30)
        good = _hub(endpoint, user="console", password="a-long-zenoh-secret")
        end = time.monotonic() + 15
        while not good.online("r1"):
            assert time.monotonic() < end, "the controller never showed with valid credentials"
            time.sleep(0.1)
        assert good.command("r1", "describe").ok
        good.close()
        for creds in (
            {"user": "console", "password": "wrong"},
            {"user": "intruder", "password": "x"},
            {},
        ):
            bad = _hub(endpoint, **creds)
            time.sleep(1.5)
            assert not bad.online("r1"), creds
            reply = bad.command("r1", "describe", timeout_s=1.0)
            assert not reply.ok and "no reply" in reply.reason, creds
            bad.close()
    finally:
        proc.terminate()
        proc.wait(15)
