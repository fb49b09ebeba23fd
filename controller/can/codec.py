"""Encode and decode the messages of ``jumbo.dbc`` with cantools, strictly.

Strict: a value outside its signal's range is an error (:class:`CanCodecError` naming message,
signal and value), never a wrapped or clipped number.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import cantools
from cantools.database.can import Database

from controller.can import dbc_path
from controller.errors import CanCodecError


@functools.cache
def database() -> Database:
    db = cantools.database.load_file(str(dbc_path()))
    assert isinstance(db, Database)
    return db


def signals_of(*messages: str) -> tuple[str, ...]:
    """The signals of these messages, message by message, each in its bit order: the DBC is the
    one list of the axes (``valve_<joint>``, ``pos_<joint>``), in the rig file's joint order."""
    db = database()
    return tuple(
        sg.name
        for name in messages
        for sg in sorted(db.get_message_by_name(name).signals, key=lambda sg: sg.start)
    )


JOINT_VALVES = signals_of("ValveCmdBoom", "ValveCmdFeed")
"""Joints 1–7 and the rock-drill feed."""
JOINT_POSITIONS = signals_of("JointPosBoom", "JointPosFeed")
"""Joints 1–7 and the rock drill."""


@functools.cache
def _ranges(name: str) -> tuple[Any, tuple[tuple[str, float, float], ...]]:
    msg = database().get_message_by_name(name)
    return msg, tuple(
        (
            s.name,
            float(s.minimum if s.minimum is not None else -math.inf),
            float(s.maximum if s.maximum is not None else math.inf),
        )
        for s in msg.signals
    )


def encode(name: str, signals: dict[str, float]) -> tuple[int, bytes]:
    """``(arbitration_id, data)``; raises :class:`CanCodecError` for a missing, non-finite or
    out-of-range value (the DBC's [min|max]), so nothing is ever wrapped or clipped.

    The range check is ours (the same test as cantools' ``strict=True``, at a fraction of its
    cost in a 100 Hz loop); the bit packing is cantools'.
    """
    msg, ranges = _ranges(name)
    for sig, lo, hi in ranges:
        v = signals.get(sig)
        if v is None:
            raise CanCodecError(f"{name}: signal {sig} missing")
        if not lo <= v <= hi:  # also False for NaN
            raise CanCodecError(f"{name}: signal {sig} = {v} is outside [{lo}, {hi}]")
    try:
        return msg.frame_id, bytes(msg.encode(signals, strict=False, scaling=True))
    except (cantools.database.EncodeError, KeyError, ValueError, OverflowError) as exc:
        raise CanCodecError(f"{name}: {exc}") from exc


def decode(frame_id: int, data: bytes) -> tuple[str, dict[str, Any]] | None:
    """``(message name, signals)``, or ``None`` for a frame id the contract does not define."""
    try:
        msg = database().get_message_by_frame_id(frame_id)
    except KeyError:
        return None
    try:
        signals = msg.decode(data, decode_choices=False)
        assert isinstance(signals, dict)
        return msg.name, signals
    except (cantools.database.DecodeError, ValueError) as exc:
        raise CanCodecError(f"{msg.name}: {exc}") from exc
