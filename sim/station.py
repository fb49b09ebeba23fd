"""The simulated total station over Zenoh: a commissioning's surveyor, for ``jumbo calibrate
--processes`` (the simulator's one Zenoh module).

The instrument stands in the simulator's process, beside the machine, and measures where the
targets on the feed beam really are (``sim.survey.measure_points``: the true boom, its droop, its
errors as built) with its noise, σ per coordinate; with ``loaded`` it measures them with the feed
pressed at its drilling feed force against a block at its front (``SimBoom.loaded_pose``), as a
commissioning presses the feed against the wall. It moves nothing and knows nothing of the
controller: the question names the targets (where the prisms are fixed on the feed, F_fs) and the
noise, the answer is their positions in the rig frame.

Key ``jumbo/sim/total_station`` on its own session, listening on loopback only (a port given by
whoever starts the simulator; no credentials: it answers where the simulated boom stands, and
takes no command).
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

STATION_KEY = "jumbo/sim/total_station"


def _config(listen: tuple[str, ...] = (), connect: tuple[str, ...] = ()) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps("peer"))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return c


class TotalStation:
    """The instrument's side: answers ``STATION_KEY`` with ``measure(points_fs, sigma_m, loaded)``
    (an array of rig-frame points), taken under ``lock`` (the simulator's step holds it)."""

    def __init__(
        self,
        endpoint: str,
        measure: Callable[[np.ndarray, float, bool], np.ndarray],
        lock: threading.Lock,
    ) -> None:
        if not endpoint.startswith("tcp/127.0.0.1:"):
            raise ValueError(f"{endpoint}: the total station listens on loopback only")
        self._measure, self._lock = measure, lock
        self.session = zenoh.open(_config(listen=(endpoint,)))
        self._q = self.session.declare_queryable(STATION_KEY, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            ask = json.loads(query.payload.to_bytes() if query.payload is not None else b"{}")
            pts = np.array(ask["targets_on_feed_m"], dtype=np.float64)
            sigma = float(ask["sigma_m"])
            if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
                raise ValueError("targets_on_feed_m: expected [[x, y, z], ...]")
            if not (0.0 <= sigma < 0.1):
                raise ValueError("sigma_m: expected 0 to 0.1 m")
            with self._lock:
                out = self._measure(pts, sigma, bool(ask.get("loaded", False)))
            answer: dict[str, Any] = {"targets_m": out.tolist()}
        except (ValueError, KeyError, TypeError) as exc:
            answer = {"error": str(exc)}
        query.reply(STATION_KEY, json.dumps(answer).encode())

    def close(self) -> None:
        self._q.undeclare()
        self.session.close()


class Surveyor:
    """The surveyor's side: one session to the instrument, one measurement per :meth:`measure`."""

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self.session = zenoh.open(_config(connect=(endpoint,)))

    def measure(
        self, targets_on_feed_m: np.ndarray, sigma_m: float, loaded: bool, timeout_s: float = 10.0
    ) -> np.ndarray:
        """The targets where they stand now (rig frame, m); ``RuntimeError`` with the
        instrument's reason, or if it does not answer within ``timeout_s`` (asked again each
        second meanwhile: a session just opened may not have reached it yet)."""
        body = json.dumps(
            {
                "targets_on_feed_m": np.asarray(targets_on_feed_m).tolist(),
                "sigma_m": sigma_m,
                "loaded": loaded,
            }
        ).encode()
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for r in self.session.get(STATION_KEY, payload=body, timeout=1.0):
                if r.ok is None:
                    continue
                answer = json.loads(r.ok.payload.to_bytes())
                if "error" in answer:
                    raise RuntimeError(f"the total station refused: {answer['error']}")
                return np.array(answer["targets_m"], dtype=np.float64)
            time.sleep(0.1)
        raise RuntimeError(f"the total station at {self.endpoint} did not answer in {timeout_s} s")

    def close(self) -> None:
        self.session.close()
