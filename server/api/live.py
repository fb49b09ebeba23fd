"""The live WebSocket of a round: a snapshot first (round detail and recent events), then state
and events as they arrive. Same login as the rest (the session cookie), same origin only."""

from __future__ import annotations

import asyncio
import contextlib

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from sqlalchemy import select

from server.api.rounds import EventOut, detail
from server.db import EventRow, RoundRow
from server.deps import MAX_ID, AppContext, websocket_user

router = APIRouter(tags=["live"])


@router.websocket("/api/rounds/{round_id}/live")
async def round_live(ws: WebSocket, round_id: int) -> None:
    ctx: AppContext = ws.app.state.ctx
    user = websocket_user(ws)
    if user is None:
        await ws.close(code=4401, reason="log in first")
        return
    with ctx.db.session() as db:
        rnd = db.get(RoundRow, round_id) if 1 <= round_id <= MAX_ID else None
        if rnd is None:
            await ws.close(code=4404, reason=f"no round {round_id}")
            return
        snap = detail(db, ctx, rnd).model_dump(mode="json")
        events = [
            EventOut.model_validate(e, from_attributes=True).model_dump(mode="json")
            for e in db.scalars(
                select(EventRow).where(EventRow.round_id == round_id).order_by(EventRow.id)
            ).all()
        ]
    await ws.accept()
    sub = ctx.live.subscribe(round_id)
    try:
        await ws.send_json({"type": "snapshot", "round": snap, "events": events})
        while True:
            msg = await sub.queue.get()
            if msg["type"] == "state":
                sub.states_queued -= 1
            await ws.send_json(msg)
    except (WebSocketDisconnect, RuntimeError, asyncio.CancelledError):
        pass
    finally:
        ctx.live.unsubscribe(round_id, sub)
        with contextlib.suppress(RuntimeError):
            await ws.close()
