"""The simulator's CAN hub: python-can-remote's server on a virtual channel, for a simulated
rig and its controller in other processes, guarded against the browser.

A hub asks for no credential (the CAN bus of a machine has none either), so it listens on
loopback (or a private network, as in docker/compose.yaml). On loopback the hub's reach is
also every web page a browser there opens: python-can-remote serves an interactive CAN page
and takes a WebSocket from any origin, so a page could send valve commands and motion enable
to the simulated machine, whatever the controller's state (a review moved the boom 0.30 rad
from ``Origin: http://evil.example`` during a latched e-stop). This hub serves no page (404)
and refuses a WebSocket that carries an ``Origin`` (403): browsers always send one, the
python-can-remote client never does.
"""

from __future__ import annotations

import logging
from http.server import HTTPServer
from typing import Any

from can_remote.server import ClientRequestHandler, RemoteServer

logger = logging.getLogger("jumbo.hub")


class GuardedHandler(ClientRequestHandler):
    """A client of the hub: its WebSocket, if it is no web page's; nothing else."""

    def do_GET(self) -> None:
        if self.headers.get("Upgrade", "").lower() != "websocket":
            self.send_error(404, "a CAN hub: no web page here")
            return
        origin = self.headers.get("Origin")
        if origin is not None:
            logger.warning("refused a WebSocket from a web page (Origin: %.200s)", origin)
            self.send_error(403, "a web page may not open the CAN bus")
            return
        self.start_websocket()


class Hub(RemoteServer):
    """python-can-remote's server with :class:`GuardedHandler` for its clients."""

    def __init__(self, host: str, port: int, **config: Any) -> None:
        self.config = config
        self.clients: list[Any] = []
        HTTPServer.__init__(self, (host, port), GuardedHandler)
        logger.info("CAN hub on ws://%s:%d/ (%s)", host, self.server_port, config)


def serve(host: str, port: int, channel: str) -> None:
    """Serve the virtual CAN channel ``channel`` until interrupted."""
    logging.basicConfig(format="%(asctime)-15s %(name)s %(message)s", level=logging.INFO)
    hub = Hub(host, port, channel=channel, bustype="virtual")
    try:
        hub.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        hub.server_close()
