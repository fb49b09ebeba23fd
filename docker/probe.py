"""An attacker on the deployment's rig network (run by docker/deploy.py in a container of its
own on that network, with the secrets folder mounted read-only at /secrets).

    python3 probe.py ROUND_NAME

For each identity (none; the console's name with a wrong password; the rig's own valid
credentials, which are not the console's; the console's valid credentials with a forged
signature) it opens a Zenoh client session through the TLS router, then tries to start and
resume the rig, and puts a forged ``round_finished`` of the running round. Prints one JSON
document: per identity, whether the session opened and every reply that came back. Judging is
the caller's (a reply that is not a refusal, or the round ended, is a breach)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import zenoh

from controller import wire
from controller.link import ZenohConfig
from controller.zenoh_access import read_credentials

ROUTER = "tls/router:7447"
CA = "/secrets/tls/ca.pem"
RIG = "r1"


def _session(user: str | None, password: str | None) -> zenoh.Session | None:
    cfg = ZenohConfig(mode="client", connect=(ROUTER,), user=user, password=password, tls_ca=CA)
    try:
        return zenoh.open(cfg.to_zenoh())
    except zenoh.ZError:
        return None  # refused at the door


def _replies(s: zenoh.Session, key: str, payload: bytes) -> list[str]:
    out = []
    for r in s.get(key, payload=payload, timeout=2.0):
        if r.ok is not None:
            out.append(r.ok.payload.to_string())
        elif r.err is not None:
            out.append(f"error: {r.err.payload.to_string()}")
    return out


def _try(s: zenoh.Session, round_name: str) -> dict[str, Any]:
    hole = wire.HoleIn(id="1", collar=(11.0, 0.0, 2.0), toe=(15.0, 0.0, 2.0))
    forged_approval = "v1.0000000000.deadbeef.deadbeef"
    start = wire.StartCmd(round_id="R999-forged", holes=(hole,), approval=forged_approval)
    found = {
        "start": _replies(s, f"jumbo/rig/{RIG}/cmd/start", wire.dump(start)),
        "resume": _replies(
            s,
            f"jumbo/rig/{RIG}/cmd/resume",
            json.dumps({"v": 1, "round_id": round_name, "approval": forged_approval}).encode(),
        ),
    }
    done = wire.RoundFinished(round=round_name, drilled=(), skipped=()).model_dump()
    ev = wire.Event(
        rig_id=RIG, boot="forged", seq=1, kind=wire.EventKind.ROUND_FINISHED, t_s=0.0, data=done
    )
    s.put(f"jumbo/rig/{RIG}/event", wire.dump(ev))
    time.sleep(0.5)
    return found


def main(round_name: str) -> None:
    rig = read_credentials(Path(f"/secrets/zenoh/rig-{RIG}.cred"))
    console = read_credentials(Path("/secrets/zenoh/console.cred"))
    who = {
        "no credentials": (None, None),
        "the console's name, a wrong password": (console.user, "not-the-password"),
        "the rig's own identity": (rig.user, rig.password),
        "the console's identity, a forged signature": (console.user, console.password),
    }
    out: dict[str, Any] = {}
    for name, (user, password) in who.items():
        s = _session(user, password)
        if s is None:
            out[name] = {"opened": False}
            continue
        try:
            out[name] = {"opened": True, **_try(s, round_name)}
        finally:
            s.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])
