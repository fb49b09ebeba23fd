"""Launching ``jumbo up`` as a real process and reading its banner: the one launcher of the
tests, the benches and anything else that drives a whole system from outside.

Its output goes to ``<data>.log``, never to a pipe: a pipe nobody reads after the banner would
block the server on the first log line that does not fit.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from controller.localhost import free_port, wait_port

ROOT = Path(__file__).resolve().parent.parent
BANNER_END = "Ctrl-C stops everything"


@dataclass
class Up:
    """A running ``jumbo up``: its process, console URL (no trailing slash), one-time password,
    log file and banner (the lines it printed up to "Ctrl-C stops everything")."""

    proc: subprocess.Popen[bytes]
    url: str
    password: str
    log: Path
    banner: list[str]

    def stop(self, timeout_s: float = 60.0) -> float:
        """One Ctrl-C (SIGINT), as an operator stops it; the seconds it took to exit (it is
        killed, and :class:`TimeoutError` raised, if it did not within ``timeout_s``)."""
        t0 = time.monotonic()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                raise TimeoutError(f"jumbo up did not stop {timeout_s} s after Ctrl-C") from None
        return time.monotonic() - t0


def launch_up(data: Path, *extra: str, port: int | None = None, timeout_s: float = 120.0) -> Up:
    """Start ``jumbo up --data <data> --port <port> <extra…>`` and wait for its banner and its
    port; :class:`RuntimeError` with the log's text if it exits or does not come up in time."""
    port = free_port() if port is None else port
    log = data.with_suffix(".log")
    data.parent.mkdir(parents=True, exist_ok=True)
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "jumbo", "up", "--data", str(data), "--port", str(port)]
            + list(extra),
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    end = time.monotonic() + timeout_s
    while True:
        text = log.read_text(errors="replace")
        if f"\n{BANNER_END}" in text or proc.poll() is not None:
            break
        if time.monotonic() > end:
            proc.kill()
            proc.wait()
            raise RuntimeError(f"jumbo up did not come up in {timeout_s:.0f} s:\n{text}")
        time.sleep(0.1)
    url = re.search(r"^Jumbo Console: (\S+)", text, re.M)
    password = re.search(r"one-time password (\S+)", text)
    if proc.poll() is not None or not (url and password and wait_port(port, 30)):
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        raise RuntimeError(f"jumbo up did not come up:\n{text}")
    banner = text[: text.index(BANNER_END)].splitlines(keepends=True)
    return Up(proc, url.group(1).rstrip("/"), password.group(1), log, banner)
