"""The simulator's CAN hub (sim/hub.py) as its own process: no web page, no WebSocket from a
web page (an ``Origin``), and the python-can-remote client's frames carried as before."""

from __future__ import annotations

import base64
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from controller.localhost import free_port, wait_port
from jumbo.processes import spawn_jumbo


@pytest.fixture
def hub(tmp_path: Path) -> Iterator[int]:
    port = free_port()
    proc = spawn_jumbo(["hub", "--port", str(port)], tmp_path / "hub.log")
    try:
        assert wait_port(port, 20), (tmp_path / "hub.log").read_text(errors="replace")
        yield port
    finally:
        proc.terminate()
        proc.wait(10)


def _get(port: int, path: str, headers: dict[str, str]) -> str:
    """The status line of one raw HTTP GET (a browser's WebSocket upgrade, or a page)."""
    lines = [f"GET {path} HTTP/1.1", f"Host: 127.0.0.1:{port}"]
    lines += [f"{k}: {v}" for k, v in headers.items()]
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        return s.recv(4096).decode(errors="replace").split("\r\n")[0]


def test_the_hub_serves_no_page_and_no_web_pages_websocket_but_carries_the_buss_frames(
    hub: int,
) -> None:
    """A review moved the simulated boom from a web page's WebSocket (``Origin:
    http://evil.example``) during a latched e-stop; python-can-remote also served its
    interactive CAN page. Both are refused; the rig's own clients, which send no Origin,
    still share the bus."""
    upgrade = {
        "Upgrade": "websocket",
        "Connection": "Upgrade",
        "Sec-WebSocket-Key": base64.b64encode(os.urandom(16)).decode(),
        "Sec-WebSocket-Version": "13",
        "Sec-WebSocket-Protocol": "can.json.v1",
    }
    for origin in ("http://evil.example", "null", "http://127.0.0.1:8000"):
        assert " 403 " in _get(hub, "/", upgrade | {"Origin": origin}), origin
    for page in ("/", "/index.html", "/../server.py"):
        assert " 404 " in _get(hub, page, {}), page
    assert " 101 " in _get(hub, "/", upgrade)  # no Origin: a python client's handshake
    url = f"ws://127.0.0.1:{hub}/"
    with (
        can.Bus(interface="remote", channel=url) as a,
        can.Bus(interface="remote", channel=url) as b,
    ):
        time.sleep(0.2)
        a.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
        got = b.recv(5.0)
        assert got is not None and got.arbitration_id == 0x123 and bytes(got.data) == b"\x01\x02"
