"""The controller's own messages, signed: the server believes a state, an event or a reply only
if the rig's controller sent it.

With the command key (:mod:`controller.approval`) the controller attaches to every ``state``
and ``event`` sample, and to every reply, the tag

    tag = hex(HMAC-SHA256(key, "jumbo-msg" 0x00 key_expr 0x00 context 0x00 payload))

where ``context`` is empty for a sample and, for a reply, the SHA-256 of the query's payload
and of the random nonce the asker attached to it (a reply answers that question only, once). Zenoh's access control already keeps other identities off
these keys; the tag also holds when the link itself is not the controller (a port taken over on
the rig's computer, a misconfigured router), since only holders of the key can make it.
"""

from __future__ import annotations

import hashlib
import hmac


def tag(key: bytes, key_expr: str, payload: bytes, context: bytes = b"") -> bytes:
    body = b"\x00".join((b"jumbo-msg", key_expr.encode(), context, payload))
    return hmac.new(key, body, hashlib.sha256).hexdigest().encode()


def reply_context(query_payload: bytes, query_nonce: bytes) -> bytes:
    """What a reply's tag binds it to: the question (its payload) and the asker's nonce (the
    query's attachment), so a recorded "ok" answers no later e-stop with the same payload."""
    return hashlib.sha256(query_payload + b"\x00" + query_nonce).hexdigest().encode()


def genuine(
    key: bytes, key_expr: str, payload: bytes, attached: bytes | None, context: bytes = b""
) -> bool:
    """``True`` when ``attached`` is the controller's tag of this message."""
    return attached is not None and hmac.compare_digest(
        attached, tag(key, key_expr, payload, context)
    )
