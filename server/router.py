"""``jumbo router``: a Zenoh router for a fleet, when no zenohd is installed (zenohd is in no
pip or Debian package; a Python session opened with ``mode: "router"`` routes the same way).
Controllers and servers connect to it as clients; it listens on the endpoints given and,
with ``--dictionary``, accepts only the users listed there and lets each do only its part
(``--rig``: the rigs it serves; :func:`controller.zenoh_access.router_access`)."""

from __future__ import annotations

import signal
import sys
import time

from controller.link import ZenohConfig, open_session
from controller.zenoh_access import CONSOLE_USER, router_access


def main(
    listen: tuple[str, ...],
    dictionary_file: str | None = None,
    rig_ids: tuple[str, ...] = (),
    console_user: str = CONSOLE_USER,
    tls: tuple[str, str] | None = None,
) -> int:
    stop = [False]  # set by a signal: a plain flag, no lock

    def on_signal(*_: object) -> None:
        stop[0] = True

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_signal)
    access = router_access(rig_ids, console_user) if dictionary_file else None
    if access is None:
        print(
            "jumbo router: WARNING: no --dictionary: any session may connect and say anything",
            file=sys.stderr,
            flush=True,
        )
    session = open_session(
        ZenohConfig(
            mode="router",
            listen=listen,
            dictionary_file=dictionary_file,
            access_control=access,
            tls_certificate=tls[0] if tls else None,
            tls_private_key=tls[1] if tls else None,
        ),
        "router",
    )
    try:
        while not stop[0]:
            time.sleep(0.2)
    finally:
        session.close()
    return 0
