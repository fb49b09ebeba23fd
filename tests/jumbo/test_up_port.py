"""``jumbo up``'s check that its port is free, against what the last run leaves behind."""

from __future__ import annotations

import socket

from jumbo.up import _port_free


def _listener() -> socket.socket:
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn binds
    s.bind(("127.0.0.1", 0))
    s.listen()
    return s


def test_a_port_the_last_run_closed_connections_on_is_free_and_a_listened_one_is_not() -> None:
    """The last run's server closed a connection first (as it does at Ctrl-C, or a client's
    'Connection: close'): that connection waits in TIME_WAIT on the port for a minute, and a
    restart must not be refused 'in use' for it; a server still listening is."""
    server = _listener()
    port = server.getsockname()[1]
    client = socket.create_connection(("127.0.0.1", port))
    conn, _ = server.accept()
    assert not _port_free("127.0.0.1", port)  # listening
    conn.close()  # the server's side closes first: its end goes to TIME_WAIT
    assert client.recv(1) == b""
    client.close()
    server.close()
    with socket.socket() as plain:  # the check the port had before: refused for a minute
        try:
            plain.bind(("127.0.0.1", port))
            lingered = False
        except OSError:
            lingered = True
    assert lingered, "no TIME_WAIT on the port: this test would show nothing"
    assert _port_free("127.0.0.1", port)
