"""``jumbo up``: the whole system on one machine.

Per rig: the CAN hub, the simulated rig (its rock built from ``--face-plan``) and the controller,
as child processes on loopback (``--no-sim``: only the controller, on a real CAN interface).
Then the server in this process, connected to every controller over Zenoh. It prints the URL and,
on an empty database, the first admin's one-time password; Ctrl-C stops everything.

The server's secret is ``JUMBO_SECRET_KEY`` or, when unset, a random one kept in
``<data_dir>/secret.key`` (mode 0600) so sessions survive a restart; there is no default secret.
The command key (``<data_dir>/command.key``, mode 0600, made on the first start) signs every
start, resume and reset; each controller is given it and takes no unsigned one, and signs
its own state, events and replies with it. The Zenoh identities (``<data_dir>/zenoh/``, mode
0600) are the console's and one per rig; each controller (or the router) admits only them, and
lets each do only its part (``controller/zenoh_access.py``).
"""

from __future__ import annotations

import os
import secrets
import socket
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from controller.approval import ensure_key, write_rig_key
from controller.errors import JumboError
from controller.localhost import free_port, wait_port
from controller.plans import Plan, dump_plan
from controller.zenoh_access import CONSOLE_USER, Install, ensure_install
from jumbo.processes import RigProcesses, spawn_jumbo
from server.zenoh_tls import Certs, ensure_certs


@dataclass(frozen=True)
class UpConfig:
    data_dir: Path
    host: str
    port: int
    rig_ids: tuple[str, ...]
    face_plan: Path
    face_plan_rig: Plan
    face: str
    seed: int
    true_rig_seed: int | None
    """The first rig's simulated machine as built (rig i gets seed + i; ``None``: as drawn)."""
    sim: bool
    can_interface: str
    can_channel: str
    viewer: bool
    rig_file: Path | None = None
    """The controllers' rig file (default the packaged drawing)."""
    penetration_m_s: float | None = None
    router: bool = False
    """Start a Zenoh router (``jumbo router``) and connect the server and every controller to
    it, as a site does with zenohd; otherwise the server connects to each controller."""


def secret_key(data_dir: Path) -> str:
    env = os.environ.get("JUMBO_SECRET_KEY")
    return env or secret_key_file(data_dir)


def secret_key_file(data_dir: Path) -> str:
    """The session secret kept in ``<data_dir>/secret.key`` (0600), made on first use."""
    path = data_dir / "secret.key"
    if path.exists():
        return path.read_text().strip()
    data_dir.mkdir(parents=True, exist_ok=True)
    key = secrets.token_urlsafe(32)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key + "\n")
    return key


def _port_free(host: str, port: int) -> bool:
    """Whether the console's server can listen on ``host:port``: bound as uvicorn binds it,
    with ``SO_REUSEADDR``, so a connection of the last run still in TIME_WAIT (a browser's, the
    server closed it at Ctrl-C: 60 s on Linux) does not read as in use; a listener does."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


@dataclass
class RouterProcess:
    """``jumbo router`` as a child, started again with the same endpoint when it dies."""

    endpoint: str
    log_path: Path
    identities: Install
    rig_ids: tuple[str, ...]
    certs: Certs
    proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        args = [
            "router",
            "--listen",
            self.endpoint,
            "--dictionary",
            str(self.identities.dictionary),
        ]
        args += [a for r in self.rig_ids for a in ("--rig", r)]
        args += [
            "--tls-cert",
            str(self.certs.certificate),
            "--tls-key",
            str(self.certs.private_key),
        ]
        self.proc = spawn_jumbo(args, self.log_path)
        if not wait_port(int(self.endpoint.rsplit(":", 1)[1]), 15):
            raise JumboError(f"the Zenoh router did not listen; see {self.log_path}")

    def dead(self) -> bool:
        return self.proc is not None and self.proc.poll() is not None

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.terminate()
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def _watch(
    rigs: list[RigProcesses], router: RouterProcess | None, stopping: threading.Event
) -> None:
    """Restart a rig process or the router that died, as a service manager would. (Children
    are started from this thread then: it lives as long as ``jumbo up``, which
    ``PR_SET_PDEATHSIG`` needs.)"""
    while not stopping.wait(0.5):
        if router is not None and router.dead() and not stopping.is_set():
            try:
                router.start()
                sys.stderr.write(f"jumbo up: restarted the Zenoh router on {router.endpoint}\n")
            except JumboError as exc:
                sys.stderr.write(f"jumbo up: {exc}\n")
        for rp in rigs:
            if rp.dead() and not stopping.is_set():
                names = rp.restart_dead()
                sys.stderr.write(f"jumbo up: rig {rp.rig_id}: restarted {', '.join(names)}\n")


def run_up(cfg: UpConfig, out: TextIO) -> int:
    import uvicorn

    from server.app import bootstrap, create_app, for_the_estop, uvicorn_options
    from server.settings import Settings

    if not _port_free(cfg.host, cfg.port):
        raise JumboError(f"{cfg.host}:{cfg.port} is in use: give another --port")
    cfg.data_dir.mkdir(parents=True, exist_ok=True)
    rigs: list[RigProcesses] = []
    stopping = threading.Event()
    router: RouterProcess | None = None
    try:
        # per-install Zenoh identities: the console, and one per rig (controller/zenoh_access.py)
        identities = ensure_install(cfg.data_dir / "zenoh", cfg.rig_ids)
        console = identities.credentials(CONSOLE_USER)
        router_endpoint = None
        certs = None
        if cfg.router:
            # TLS as on a site, where the router is on another host
            certs = ensure_certs(identities.folder / "tls", ["127.0.0.1", "localhost"])
            router_endpoint = f"tls/127.0.0.1:{free_port()}"
            router = RouterProcess(
                router_endpoint, cfg.data_dir / "router.log", identities, cfg.rig_ids, certs
            )
            router.start()
        # the master key: the server signs start, resume and reset for each rig with that rig's
        # key, derived from it; each controller holds only its own (controller/approval.py)
        command_key = cfg.data_dir / "command.key"
        master = ensure_key(command_key)
        for i, rig_id in enumerate(cfg.rig_ids):
            work = cfg.data_dir / "rigs" / rig_id
            work.mkdir(parents=True, exist_ok=True)
            plan_file = work / "face-plan-rig.json"
            plan_file.write_text(dump_plan(cfg.face_plan_rig, "json"), encoding="utf-8")
            rp = RigProcesses(
                plan_file,
                work,
                rig_id=rig_id,
                face=cfg.face,
                seed=cfg.seed + i,
                true_rig_seed=None if cfg.true_rig_seed is None else cfg.true_rig_seed + i,
                rig_file=cfg.rig_file,
                penetration_m_s=cfg.penetration_m_s,
                face_scan=True,
                router=router_endpoint,
                command_key=write_rig_key(master, rig_id, work / f"rig-{rig_id}.key"),
                zenoh_identities=identities,
                tls_ca=certs.ca if certs else None,
            )
            if cfg.sim:
                rp.start_all()
            else:
                rp.start_controller(cfg.can_interface, cfg.can_channel)
            rigs.append(rp)
        settings = Settings(
            data_dir=cfg.data_dir,
            host=cfg.host,
            port=cfg.port,
            rig_ids=cfg.rig_ids,
            zenoh_mode="client" if router_endpoint else "peer",
            zenoh_connect=(router_endpoint,)
            if router_endpoint
            else tuple(rp.zenoh_endpoint for rp in rigs),
            zenoh_user=console.user,
            zenoh_password=console.password,
            zenoh_tls_ca=certs.ca if certs else None,
            secret_key=secret_key(cfg.data_dir),
            command_key_file=command_key,
            secure_cookies=cfg.host not in ("127.0.0.1", "localhost", "::1"),
            viewer=cfg.viewer,
            sim_as_drilled={rp.rig_id: rp.as_drilled for rp in rigs} if cfg.sim else {},
            sim_face_scan={rp.rig_id: rp.face_scan_file for rp in rigs} if cfg.sim else {},
            face_plan=rigs[0].plan_rig_json if cfg.sim else None,
        )
        ctx, first_password = bootstrap(settings)
        threading.Thread(
            target=_watch, args=(rigs, router, stopping), name="rig-watchdog", daemon=True
        ).start()
        app = create_app(ctx)
        url = f"http://{cfg.host}:{cfg.port}/"
        out.write(f"Jumbo Console: {url}\n")
        out.write(
            f"rigs: {', '.join(cfg.rig_ids)} ({'simulated, rock from ' + str(cfg.face_plan) if cfg.sim else cfg.can_interface + '/' + cfg.can_channel})\n"
        )
        out.write(f"data: {cfg.data_dir.resolve()}\n")
        if router_endpoint:
            out.write(f"zenoh router: {router_endpoint}\n")
        if first_password:
            out.write(
                f"first start: log in as admin with the one-time password {first_password}\n"
                "(shown once; you choose a new one at the first login)\n"
            )
        out.write("Ctrl-C stops everything.\n")
        out.flush()
        for_the_estop()
        uvicorn.run(
            app,
            host=cfg.host,
            port=cfg.port,
            proxy_headers=False,  # no proxy in front of `jumbo up`: X-Forwarded-For is ignored
            **uvicorn_options(),
        )
    finally:
        stopping.set()
        for rp in rigs:
            rp.stop()
        if router is not None:
            router.stop()
    sys.stderr.write("jumbo up: stopped\n")
    return 0
