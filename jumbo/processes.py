"""Start, watch and stop the three rig-side processes: CAN hub, simulated rig, controller.

Every one binds to 127.0.0.1 only, on free ports chosen here. Children are started with
``python -m <package> <command>`` (:data:`PACKAGE_OF`) so each is a real, separate process; :meth:`RigProcesses.stop`
sends SIGTERM, waits, then SIGKILL. :meth:`RigProcesses.dead` names a child that died. On
Linux each child also gets SIGTERM from the kernel when its parent dies (``PR_SET_PDEATHSIG``),
so a ``jumbo round`` killed with SIGKILL leaves no orphans holding the CAN hub or the rig. (The
kernel sends it when the *thread* that started the child ends: start children from a thread that
lives as long as they should.)
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from controller.child import PARENT_ENV
from controller.localhost import free_port, wait_port
from controller.zenoh_access import Install, rig_user

if TYPE_CHECKING:
    from server.link import RigClient

PACKAGE_OF = {"controller": "controller", "sim": "sim", "hub": "sim", "router": "server"}
"""The package whose ``python -m`` runs each rig-side command: a rig's controller needs no
server or simulator installed to run."""


def spawn_jumbo(args: list[str], log_path: Path) -> subprocess.Popen[bytes]:
    """``jumbo ARGS`` as a child in its own session, output appended to ``log_path``; it gets
    SIGTERM when this process dies (:func:`die_with_parent`, via ``JUMBO_PARENT_PID``)."""
    log = open(log_path, "ab")  # noqa: SIM115 (the child owns it)
    return subprocess.Popen(
        [sys.executable, "-m", PACKAGE_OF.get(args[0], "jumbo"), *args],
        stdout=log,
        stderr=log,
        cwd=Path(__file__).resolve().parent.parent,
        start_new_session=True,
        env={**os.environ, PARENT_ENV: str(os.getpid())},
    )


SIM_LINK_FEEDBACK_TIMEOUT_S = 0.25
"""The controller's CAN feedback timeout on the simulated link (three Python processes through a
websocket hub, sharing the computer's CPUs with the server and a browser; here a VM whose host
steals about 6 % of its CPU time) instead of a real rig's 100 ms (the rig file's): there, stalls
of a little over 100 ms stopped test rounds for "lost CAN feedback" although no machine had gone
silent. A controller on a real bus keeps the rig file's value. The same figure is the link jitter
the safety monitor allows there (``[safety] link_jitter_s``, 10 ms on a real bus): frames that
arrive in bursts would otherwise look like a boom that does not follow its valves."""


SIM_LINK_FOLLOW_PERSIST_S = 0.05
"""On the simulated link a follow miss under twice its tolerance must last 50 ms (the rig file's
``[safety] follow_persist_s`` says why; a real bus keeps 0)."""


@dataclass
class RigProcesses:
    plan_rig_json: Path
    workdir: Path
    rig_id: str = "r1"
    face: str = "smooth"
    seed: int = 1
    true_rig_seed: int | None = 1
    """The simulated machine as built (``None``: as drawn)."""
    rig_file: Path | None = None
    """The controller's rig file (a calibrated one from ``jumbo calibrate``); default the
    packaged drawing."""
    time_scale: float = 1.0
    penetration_m_s: float | None = None
    face_scan: bool = False
    """The simulated scanner writes its scan of the face to :attr:`face_scan_file` at start."""
    paper_faithful: bool = False
    """The controller runs the paper's strictly sequential Algorithm 1 (``--paper-faithful``)."""
    router: str | None = None
    """A Zenoh router's endpoint: the controller connects to it as a client instead of listening."""
    command_key: Path | None = None
    """The server's command key (``jumbo up``): the controller then takes only signed commands."""
    tls_ca: Path | None = None
    """With a ``tls/`` router: the authority its certificate is checked against."""
    zenoh_identities: Install | None = None
    """The install's Zenoh identities (``jumbo up``): the controller then admits only the
    console (peer) or logs in to the router as ``rig-<id>``."""
    supervision_timeout_s: float | None = None
    """The controller's supervision timeout, if not the rig file's (0.5 s): for a supervisor
    that shares its process with other work, as a server inside a test run."""
    total_station_port: int | None = None
    """The simulator's total station answers on this loopback port (``jumbo calibrate
    --processes``; :attr:`total_station`)."""
    insecure: bool = False
    """Start the controller with ``--insecure``: without a command key, or listening without the
    identities' dictionary (a test bench on loopback); it refuses to start so otherwise."""
    can_port: int = field(default_factory=free_port)
    zenoh_port: int = field(default_factory=free_port)
    children: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)
    _args: dict[str, list[str]] = field(default_factory=dict, repr=False)
    restarts: dict[str, int] = field(default_factory=dict)

    @property
    def zenoh_endpoint(self) -> str:
        """Where the controller is reached: the router when there is one, else its own port."""
        return self.router or f"tcp/127.0.0.1:{self.zenoh_port}"

    @property
    def total_station(self) -> str | None:
        """The simulated total station's Zenoh endpoint, if it has one."""
        if self.total_station_port is None:
            return None
        return f"tcp/127.0.0.1:{self.total_station_port}"

    @property
    def as_drilled(self) -> Path:
        return self.workdir / "as-drilled.json"

    @property
    def face_scan_file(self) -> Path:
        return self.workdir / "face-scan.ply"

    @property
    def sim_faults(self) -> Path:
        """The simulated machine's fault switches (``jumbo sim --faults``; sim/faultfile.py)."""
        return self.workdir / "sim-faults.json"

    @property
    def journal(self) -> Path:
        return self.workdir / f"{self.rig_id}.journal"

    def _spawn(self, name: str, args: list[str]) -> None:
        self._args[name] = args
        self.children[name] = spawn_jumbo(args, self.workdir / f"{name}.log")

    def start_hub(self) -> None:
        self._spawn("hub", ["hub", "--port", str(self.can_port)])
        if not wait_port(self.can_port, 10):
            raise RuntimeError(
                f"CAN hub did not listen on {self.can_port}; see {self.workdir / 'hub.log'}"
            )

    def start_sim(self) -> None:
        self._spawn(
            "sim",
            [
                "sim",
                str(self.plan_rig_json),
                "--can-channel",
                f"ws://127.0.0.1:{self.can_port}",
                "--face",
                self.face,
                "--seed",
                str(self.seed),
                *(
                    ["--ideal-rig"]
                    if self.true_rig_seed is None
                    else ["--true-rig-seed", str(self.true_rig_seed)]
                ),
                "--as-drilled",
                str(self.as_drilled),
                "--time-scale",
                str(self.time_scale),
                "--faults",
                str(self.sim_faults),
                *(["--penetration", str(self.penetration_m_s)] if self.penetration_m_s else []),
                *(["--face-scan", str(self.face_scan_file)] if self.face_scan else []),
                *(["--total-station", self.total_station] if self.total_station else []),
            ],
        )

    def start_controller(self, can_interface: str = "remote", can_channel: str = "") -> None:
        """The controller on this set's hub, or on a real bus (``socketcan``, ``can0``)."""
        self._spawn(
            "controller",
            [
                "controller",
                "--rig-id",
                self.rig_id,
                "--can-interface",
                can_interface,
                "--can-channel",
                can_channel or f"ws://127.0.0.1:{self.can_port}",
                *(
                    ["--zenoh-mode", "client", "--connect", self.router]
                    if self.router
                    else ["--listen", self.zenoh_endpoint]
                ),
                "--journal",
                str(self.journal),
                "--time-scale",
                str(self.time_scale),
                *(
                    [
                        "--feedback-timeout",
                        str(SIM_LINK_FEEDBACK_TIMEOUT_S),
                        "--link-jitter",
                        str(SIM_LINK_FEEDBACK_TIMEOUT_S),
                        "--follow-persist",
                        str(SIM_LINK_FOLLOW_PERSIST_S),
                    ]
                    if can_interface == "remote"
                    else []
                ),
                *(["--command-key", str(self.command_key)] if self.command_key else []),
                *(["--rig", str(self.rig_file)] if self.rig_file else []),
                # the simulated rock, as a site knows its own rock: the round time predicted so
                *(
                    ["--expected-penetration", str(self.penetration_m_s)]
                    if self.penetration_m_s
                    else []
                ),
                *(
                    ["--supervision-timeout", str(self.supervision_timeout_s)]
                    if self.supervision_timeout_s
                    else []
                ),
                *self._zenoh_identity_args(),
                *(["--tls-ca", str(self.tls_ca)] if self.tls_ca else []),
                *(["--insecure"] if self.insecure else []),
                *(["--paper-faithful"] if self.paper_faithful else []),
            ],
        )

    def _zenoh_identity_args(self) -> list[str]:
        ids = self.zenoh_identities
        if ids is None:
            return []
        if self.router:
            return ["--zenoh-credentials", str(ids.credentials_file(rig_user(self.rig_id)))]
        return ["--zenoh-dictionary", str(ids.console_dictionary)]

    def start_all(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.start_hub()
        self.start_sim()
        self.start_controller()

    def restart_dead(self) -> list[str]:
        """Start again, with the same arguments, every child that died (a supervisor's job:
        systemd's ``Restart=always`` on a rig). A dead hub takes the simulator and the
        controller with it: their buses are gone, so they are restarted after it. Returns the
        names restarted."""
        dead = [n for n, p in self.children.items() if p.poll() is not None]
        if "hub" in dead:
            dead = ["hub", "sim", "controller"]
        for name in ("hub", "sim", "controller"):
            if name not in dead or name not in self._args:
                continue
            p = self.children[name]
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGTERM)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(5)
            self._spawn(name, self._args[name])
            self.restarts[name] = self.restarts.get(name, 0) + 1
            if name == "hub":
                wait_port(self.can_port, 10)
        return [n for n in ("hub", "sim", "controller") if n in dead]

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        p = self.children[name]
        os.killpg(p.pid, sig)
        p.wait(10)

    def dead(self) -> str | None:
        for name, p in self.children.items():
            if p.poll() is not None:
                return f"{name} exited with {p.returncode}"
        return None

    def stop(self) -> None:
        """SIGTERM to every child at once, one shared 5 s for all of them to exit, then
        SIGKILL for any still there: a slow child (a Zenoh session closing on a loaded machine)
        no longer makes the others wait their turn (it was up to 10 s per child, in turn)."""
        live = [
            p
            for n in ("controller", "sim", "hub")
            if (p := self.children.get(n)) and p.poll() is None
        ]
        for p in live:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        for p in live:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(max(0.0, deadline - time.monotonic()))
        for p in live:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)


def supervised_console(
    rp: RigProcesses, identities: Install, command_key: bytes, timeout_s: float = 30.0
) -> RigClient:
    """A client of ``rp``'s controller logged in as the console, its heartbeat sent and seen,
    the machine ready: what ``jumbo round`` and ``jumbo calibrate --processes`` drive the rig
    with. ``command_key``: the master key (the controller's state and replies count only if it
    signed them). :class:`~controller.errors.JumboError` naming what is missing otherwise."""
    from controller.errors import JumboError
    from controller.link import ZenohConfig
    from controller.zenoh_access import CONSOLE_USER
    from server.link import RigClient

    console = identities.credentials(CONSOLE_USER)
    client = RigClient(
        rp.rig_id,
        ZenohConfig(connect=(rp.zenoh_endpoint,), user=console.user, password=console.password),
        command_key=command_key,
    )
    try:
        if not client.wait_online(timeout_s):
            raise JumboError(
                f"the controller did not come online; see {rp.workdir / 'controller.log'}"
            )
        client.start_heartbeat()
        end = time.monotonic() + timeout_s
        # The controller refuses a start until it has heard this process's heartbeat: wait for
        # its state to say so, not only for the machine.
        while not (client.state and client.state.machine_ok and client.state.supervised):
            if time.monotonic() > end or rp.dead():
                why = rp.dead() or (
                    "no feedback"
                    if not (client.state and client.state.machine_ok)
                    else "our heartbeat not seen by the controller"
                )
                raise JumboError(f"the simulated rig is not ready ({why}); see {rp.workdir}")
            time.sleep(0.1)
    except BaseException:
        client.close()
        raise
    return client
