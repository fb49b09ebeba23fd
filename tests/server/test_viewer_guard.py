"""viser's own port answers only the console's proxy (server/viewer.py ``_guarded_serve``): the
viewer's token, the port's loopback address in ``Host`` and no ``Origin``; any one of them wrong
is a 403, for a page and for a WebSocket."""

from __future__ import annotations

import asyncio

import httpx
import pytest
import viser
import websockets

from controller.localhost import free_port
from server.viewer import TOKEN_HEADER, _guarded_serve

TOKEN = "a-token-only-the-proxy-knows"


@pytest.fixture(scope="module")
def port() -> int:
    with _guarded_serve(TOKEN):
        server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield server.get_port()  # type: ignore[misc]
    server.stop()


def _get(port: int, **headers: str | bytes) -> httpx.Response:
    return httpx.get(f"http://127.0.0.1:{port}/", headers=headers, timeout=10)


def test_the_proxy_is_served(port: int) -> None:
    r = _get(port, **{TOKEN_HEADER: TOKEN})
    assert r.status_code == 200 and "<html" in r.text.lower()


@pytest.mark.parametrize(
    "headers",
    [
        {},
        {TOKEN_HEADER: "wrong"},
        {TOKEN_HEADER: TOKEN + "x"},
        {TOKEN_HEADER: b"\xe9" * 5},  # not ASCII
        {TOKEN_HEADER: TOKEN, "Host": "attacker.example"},
        {TOKEN_HEADER: TOKEN, "Host": "localhost"},
        {TOKEN_HEADER: TOKEN, "Origin": "http://attacker.example"},
        {TOKEN_HEADER: TOKEN, "Origin": "null"},
    ],
)
def test_anything_else_is_refused(port: int, headers: dict[str, str | bytes]) -> None:
    r = _get(port, **headers)
    assert r.status_code == 403 and "<html" not in r.text.lower(), (headers, r.text[:100])


def test_websockets_need_the_same(port: int) -> None:
    async def status(headers: dict[str, str]) -> int:
        try:
            async with websockets.connect(
                f"ws://127.0.0.1:{port}",
                additional_headers=headers,
                subprotocols=["viser-v1"],  # type: ignore[list-item]
            ):
                return 101  # switched: the handshake went through
        except websockets.InvalidStatus as exc:
            return int(exc.response.status_code)

    assert asyncio.run(status({})) == 403
    assert asyncio.run(status({TOKEN_HEADER: TOKEN, "Origin": "http://attacker.example"})) == 403
    assert asyncio.run(status({TOKEN_HEADER: TOKEN})) == 101
