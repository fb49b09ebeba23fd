"""Rigs: which are online (Zenoh liveliness), their latest state, their description."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter, HTTPException, Request
from pydantic import BaseModel
from sqlalchemy.orm import Session

from controller import wire
from server.api.rounds import refuse_unanswered, unconfirmed
from server.db import utcnow
from server.deps import AppContext, Caller, CtxDep, DbDep, Operator, Viewer, allowed
from server.lanes import in_lane
from server.rounds import (
    ESTOP_RECORD_ATTEMPTS,
    STOPPED,
    RoundStatus,
    audit,
    audit_apart,
    record_estop,
    rig_round_here,
    round_to_record,
    viewed_round,
)
from server.strictjson import StrictJsonRoute

router = APIRouter(route_class=StrictJsonRoute, prefix="/api/rigs", tags=["rigs"])


class RigOut(BaseModel):
    rig_id: str
    online: bool
    state: dict[str, Any] | None
    viewer_round: int | None = None
    """The round whose holes the rig's 3D view shows (:func:`server.rounds.viewed_round`)."""


@router.get("", response_model=list[RigOut])
def list_rigs(caller: Viewer, ctx: CtxDep, db: DbDep) -> list[RigOut]:
    out = []
    for rig_id in ctx.settings.rig_ids:
        st = ctx.hub.state(rig_id) if ctx.hub else None
        shown = viewed_round(db, rig_id, st.round_id if st else None)
        out.append(
            RigOut(
                rig_id=rig_id,
                online=bool(ctx.hub and ctx.hub.online(rig_id)),
                state=st.model_dump(mode="json") if st else None,
                viewer_round=shown.id if shown is not None else None,
            )
        )
    return out


@router.get("/{rig_id}")
def describe_rig(rig_id: str, caller: Viewer, ctx: CtxDep) -> dict[str, Any]:
    """The rig model and its URDF, as the rig's controller describes itself."""
    if rig_id not in ctx.settings.rig_ids:
        raise HTTPException(404, f"no rig {rig_id!r}")
    if ctx.hub is None or not ctx.hub.online(rig_id):
        raise HTTPException(409, f"rig {rig_id} is offline")
    reply = ctx.hub.command(rig_id, "describe")
    if not reply.ok:
        raise HTTPException(409, f"rig {rig_id}: {reply.reason}")
    try:
        return wire.DescribeReply.model_validate(reply.data).model_dump(mode="json")
    except ValueError as exc:
        raise HTTPException(502, f"rig {rig_id}: its description is not a rig's: {exc}") from None


def estop_caller(ctx: AppContext, request: Request) -> Caller:
    """An operator's login, checked by reading only: an e-stop never waits for a write lock."""
    with ctx.db.session() as db:
        return allowed(request, db, "operator", touch=False)


@router.post("/{rig_id}/estop")
async def estop_rig(rig_id: str, request: Request, ctx: CtxDep) -> dict[str, Any]:
    """Emergency stop of a rig whatever it is doing (the console's always-visible button).
    The rig is commanded first, on the ``estop`` lane (:mod:`server.lanes`: never queued behind
    uploads or logins); the round's status and the audit are written after the answer, on the
    rig-event worker (with the retries of a locked database)."""
    caller = await in_lane("estop", estop_caller, ctx, request)
    if rig_id not in ctx.settings.rig_ids:
        raise HTTPException(404, f"no rig {rig_id!r}")
    hub = ctx.hub
    if hub is None:
        raise HTTPException(409, "this server has no link to the rigs (started without one)")
    reason = f"console e-stop by {caller.name}"
    reply = await in_lane("estop", hub.command, rig_id, "estop", {"reason": reason})
    at = utcnow()
    st = hub.state(rig_id)

    def on_round(db: Session) -> int | None:
        return rig_round_here(db, rig_id, st.round_id if st else None)

    if not reply.ok:
        unconfirmed(ctx, caller.name, on_round, at, f"rig {rig_id}: {reply.reason}")
        raise HTTPException(409, f"rig {rig_id} did not confirm the e-stop: {reply.reason}")

    def record(db: Session) -> None:
        record_estop(db, caller.name, on_round(db), at, f"rig {rig_id}")

    hub.defer(
        lambda: ctx.db.run(record, ESTOP_RECORD_ATTEMPTS)
    )  # after the answer, on the rig-event worker
    # the rig's own name of the round it was on (whether it is ours is the worker's question)
    return {"ok": True, "rig_id": rig_id, "rig_round": st.round_id if st else None}


@router.post("/{rig_id}/reset")
def reset_rig(rig_id: str, caller: Operator, db: DbDep, ctx: CtxDep) -> dict[str, Any]:
    """Clear the rig's latched e-stop (or acknowledge its fault): a deliberate act, audited.
    Nothing moves: the rig ends idle, or paused with its round to resume."""
    if rig_id not in ctx.settings.rig_ids:
        raise HTTPException(404, f"no rig {rig_id!r}")
    if ctx.hub is None:
        raise HTTPException(409, "this server has no link to the rigs (started without one)")
    approval = ctx.approval("reset", rig_id, "", caller.name)
    reply = ctx.hub.command(rig_id, "reset", {"by": caller.name, "approval": approval})
    st = ctx.hub.state(rig_id)
    rid = rig_round_here(db, rig_id, st.round_id if st else None)
    refuse_unanswered(ctx.db, caller.name, "reset", rid, rig_id, reply)
    if not reply.ok:
        raise HTTPException(409, f"rig {rig_id} refused the reset: {reply.reason}")
    if rid:
        ctx.answered_at[rid] = time.monotonic()  # the rig's states before it: stale
    rnd = round_to_record(db, rid) if rid else None  # to record what the rig did, as it is now
    phase = reply.data.get("phase")
    what = f"rig {rig_id}: {reply.reason or phase}"
    if rid and rnd is None:  # the rig has reset: said, not refused
        audit_apart(ctx.db, caller.name, "reset", rid, what)
    else:
        if rnd is not None and rnd.status in STOPPED and phase == "PAUSED":
            rnd.status = RoundStatus.PAUSED
        audit(db, caller.name, "reset", rid, what)
    return {"ok": True, "rig_id": rig_id, "round_id": rid, "phase": phase, "reason": reply.reason}
