"""The server's commands: the server alone, its users, the fleet's Zenoh router, TLS.

    jumbo serve                                          the server alone (JUMBO_* settings)
    jumbo user add NAME --role viewer|operator|admin     a user (password from stdin)
    jumbo router --listen E [--dictionary F --rig R ...] [--tls-cert C --tls-key K]
    jumbo certs DIR --host H [--host H ...]              a private TLS authority, the router's cert

Also ``python -m server ...``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

from controller.commandline import EXIT_OK, Subparsers, add_rt_priority
from controller.errors import JumboError


def cmd_serve(args: argparse.Namespace, out: TextIO) -> int:
    """The server alone, for a control room: every setting from ``JUMBO_*`` (README)."""
    import uvicorn
    from pydantic import ValidationError

    from server.app import bootstrap, create_app, for_the_estop, uvicorn_options
    from server.settings import Settings

    try:
        settings = Settings()
    except ValidationError as exc:
        raise JumboError(f"server settings: {exc}") from None
    ctx, first_password = bootstrap(settings)
    if first_password:
        out.write(f"first start: admin's one-time password {first_password}\n")
        out.flush()
    for_the_estop()
    uvicorn.run(
        create_app(ctx),
        host=settings.host,
        port=settings.port,
        proxy_headers=bool(settings.trusted_proxies),
        forwarded_allow_ips=list(settings.trusted_proxies) or None,
        **uvicorn_options(),
    )
    return EXIT_OK


def cmd_user_add(args: argparse.Namespace, out: TextIO) -> int:
    import os

    from server.auth import AuthError, add_user
    from server.db import open_database

    data = Path(args.data or os.environ.get("JUMBO_DATA_DIR", "var/up"))
    url = os.environ.get("JUMBO_DATABASE_URL") or f"sqlite:///{(data / 'jumbo.db').resolve()}"
    password = sys.stdin.readline().rstrip("\n")
    db = open_database(url)
    try:
        with db.session() as s:
            add_user(s, args.name, password, args.role)
    except AuthError as exc:
        raise JumboError(f"user {args.name}: {exc}") from None
    from sqlalchemy.engine import make_url

    where = make_url(url).render_as_string(hide_password=True)
    out.write(f"user {args.name} added ({args.role}) to {where}\n")
    return EXIT_OK


def cmd_router(args: argparse.Namespace, out: TextIO) -> int:
    """A Zenoh router (a Python session in router mode) for a fleet."""
    from controller.child import die_with_parent
    from controller.rt_priority import enter_realtime
    from server.router import main as router_main

    die_with_parent()
    # before the session opens: its runtime's threads, started then, inherit it (the rig link's
    # supervision heartbeats pass through the router)
    enter_realtime("router", args.rt_priority)
    if args.dictionary and not args.rig:
        raise JumboError("router: --dictionary needs the rigs it serves (--rig, repeatable)")
    if bool(args.tls_cert) != bool(args.tls_key):
        raise JumboError("router: --tls-cert and --tls-key go together")
    return router_main(
        tuple(args.listen),
        args.dictionary,
        tuple(args.rig),
        args.console_user,
        (args.tls_cert, args.tls_key) if args.tls_cert else None,
    )


def cmd_certs(args: argparse.Namespace, out: TextIO) -> int:
    """A private authority and the router's certificate, for the rig link across hosts."""
    from server.zenoh_tls import make_certs

    certs = make_certs(Path(args.out), args.host)
    out.write(
        f"authority {certs.ca} (give it to the server and every controller: --tls-ca)\n"
        f"router certificate {certs.certificate}, key {certs.private_key} (mode 0600)\n"
    )
    return EXIT_OK


def add_commands(sub: Subparsers) -> None:
    router = sub.add_parser("router", help="a Zenoh router for a fleet (instead of zenohd)")
    router.add_argument(
        "--listen", action="append", required=True, help="endpoint, e.g. tcp/127.0.0.1:7447"
    )
    router.add_argument(
        "--dictionary",
        help="file of user:password lines it accepts; with it, access control is on",
    )
    router.add_argument(
        "--rig",
        action="append",
        default=[],
        help="a rig it serves (repeatable): only rig-<id> may answer and publish for it",
    )
    router.add_argument("--console-user", default="console", help="the server's identity")
    router.add_argument("--tls-cert", help="certificate for tls/ listeners (jumbo certs)")
    router.add_argument("--tls-key", help="its private key")
    add_rt_priority(router)
    router.set_defaults(func=cmd_router)
    certs = sub.add_parser(
        "certs", help="a private TLS authority and the router's certificate (rig link)"
    )
    certs.add_argument("out", help="folder to write ca.pem, router.pem, router.key to")
    certs.add_argument(
        "--host",
        action="append",
        required=True,
        help="a name or address the router is reached by (repeatable)",
    )
    certs.set_defaults(func=cmd_certs)
    serve = sub.add_parser("serve", help="the server alone; settings from JUMBO_* variables")
    serve.set_defaults(func=cmd_serve)
    user = sub.add_parser("user", help="users of the console")
    usub = user.add_subparsers(dest="user_cmd", required=True)
    uadd = usub.add_parser("add", help="add a user; the password is read from stdin")
    uadd.add_argument("name")
    uadd.add_argument("--role", choices=("viewer", "operator", "admin"), required=True)
    uadd.add_argument(
        "--data",
        help="data directory (default: JUMBO_DATA_DIR or var/up, jumbo up's; jumbo serve's is "
        "var/data); JUMBO_DATABASE_URL overrides it",
    )
    uadd.set_defaults(func=cmd_user_add)


if __name__ == "__main__":  # ``python -m server.cli``, as ``python -m server``
    from controller.commandline import run

    sys.exit(run("python -m server", [add_commands]))
