"""The live WebSocket of a round: a snapshot first (round detail and recent events), then state
and events as they arrive. Same login as the rest (the session cookie), same origin only."""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import select

from server.api.rounds import EventOut, detail_shown
from server.db import EventRow, RoundRow
from server.deps import MAX_ID, AppContext, canonical_id, websocket_login
from server.responses import json_frame, json_list, json_message, json_text_with
from server.strictjson import StrictJsonRoute

router = APIRouter(route_class=StrictJsonRoute, tags=["live"])


@dataclass(frozen=True)
class Snapshot:
    text: str
    """The socket's first text frame: the round's detail and every event so far."""
    last_event_id: int
    """The newest event in it (0: none): an event published meanwhile and queued with an id
    at most this is in it already, and is not sent again."""


def _snapshot(ctx: AppContext, round_id: int) -> Snapshot | None:
    """The round's detail and every event so far, as the socket's first text frame, made on a
    worker thread: it reads the database, and its JSON (a 2000-hole round's is some 0.75 MB,
    its holes' kept, :func:`~server.api.rounds.shown_holes`) is no work for the event loop
    that answers the e-stop."""
    with ctx.db.session() as db:
        rnd = db.get(RoundRow, round_id) if 1 <= round_id <= MAX_ID else None
        if rnd is None:
            return None
        events = [
            EventOut.model_validate(e, from_attributes=True)
            for e in db.scalars(
                select(EventRow).where(EventRow.round_id == round_id).order_by(EventRow.id)
            ).all()
        ]
        d, shown = detail_shown(db, ctx, rnd, keep=True)
        text = json_message(
            {
                "type": '"snapshot"',
                "round": json_text_with(d, "holes", shown.json_text),
                "events": json_list(events),
            }
        )
        return Snapshot(text, events[-1].id if events else 0)


async def _until_gone(ws: WebSocket) -> None:
    """Returns when the browser leaves (or closes): the console sends nothing on this socket."""
    with contextlib.suppress(WebSocketDisconnect, RuntimeError, OSError):
        while (await ws.receive())["type"] != "websocket.disconnect":
            pass


@router.websocket("/api/rounds/{round_id}/live")
async def round_live(ws: WebSocket, round_id: str) -> None:
    """Nothing here touches the database on the event loop: the login check and the snapshot
    run on worker threads. The handler ends when the browser leaves (even with nothing to
    send: a shutdown must not wait for it) and when its login session ends."""
    ctx: AppContext = ws.app.state.ctx
    login = await run_in_threadpool(websocket_login, ws)
    if login is None:
        await ws.close(code=4401, reason="log in first")
        return
    rid = canonical_id(round_id)  # as the HTTP routes take it: digits, no sign or zeros
    if rid is None:
        await ws.close(code=4404, reason=f"no round {round_id[:20]!r}")
        return
    # subscribed before the snapshot is read: an event stored meanwhile is in the snapshot or
    # in the queue (or both: sent once), never in neither
    sub = ctx.live.subscribe(rid, login[1])
    gone: asyncio.Future[None] | None = None
    try:
        snap = await run_in_threadpool(_snapshot, ctx, rid)
        if snap is None:
            await ws.close(code=4404, reason=f"no round {round_id[:20]!r}")
            return
        await ws.accept()
        if await run_in_threadpool(websocket_login, ws) is None:  # logged out since the check
            await ws.close(code=4401, reason="logged out")
            return
        gone = asyncio.ensure_future(_until_gone(ws))
        await ws.send_text(snap.text)
        while True:
            get = asyncio.ensure_future(sub.queue.get())
            await asyncio.wait({get, gone}, return_when=asyncio.FIRST_COMPLETED)
            if not get.done():
                get.cancel()
                return
            msg = get.result()
            if msg["type"] == "logout":
                await ws.close(code=4401, reason="logged out")
                return
            if msg["type"] == "state":
                sub.states_queued -= 1
            if msg["type"] == "event" and msg["id"] <= snap.last_event_id:
                continue  # in the snapshot already
            await ws.send_text(json_frame(msg))
    except (WebSocketDisconnect, RuntimeError, OSError, asyncio.CancelledError):
        pass  # the browser went away (uvicorn's ClientDisconnected is an OSError)
    finally:  # whatever ended it (an error in the second login check too): no subscriber left
        if gone is not None:
            gone.cancel()
        ctx.live.unsubscribe(rid, sub)
        with contextlib.suppress(RuntimeError, WebSocketDisconnect, OSError):
            await ws.close()  # the browser may be gone already: that is the normal end
