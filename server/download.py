"""File names as users give them: an upload's, kept as it can be shown (:func:`upload_name`),
and ``Content-Disposition: attachment`` for one (RFC 6266 with the
RFC 5987 ``filename*``): an ASCII fallback of safe characters in ``filename="…"``, and the exact
name percent-encoded as UTF-8 in ``filename*=UTF-8''…``. No quote, backslash, control character
or non-ASCII byte ever reaches the header itself."""

from __future__ import annotations

import re
import unicodedata
from urllib.parse import quote

from controller.text import shown

_UNSAFE = re.compile(r"[^A-Za-z0-9._ ()+-]")


def attachment(filename: str, default: str = "download") -> str:
    """``plan "ø".json`` → ``attachment; filename="plan _o_.json"; filename*=UTF-8''plan%20%22%C3%B8%22.json``
    (control and surrogate characters dropped, path separators made ``_``)."""
    name = "".join(c for c in filename if unicodedata.category(c)[0] != "C")[:200].strip()
    name = name.replace("/", "_").replace("\\", "_") or default
    ascii_name = unicodedata.normalize("NFKD", name).encode("ascii", "ignore").decode()
    fallback = _UNSAFE.sub("_", ascii_name).strip(" .") or default
    return f"attachment; filename=\"{fallback}\"; filename*=UTF-8''{quote(name, safe='')}"


UPLOAD_NAME_CHARS = 200
"""An upload's file name is kept to this many characters (the database's column is 255)."""


def upload_name(filename: str | None, default: str) -> str:
    """An upload's file name as it is stored and shown: canonical form, no character that shows
    nothing or reorders the text (a right-to-left override makes ``plan‮nosj.exe`` read
    ``planexe.json``), at most :data:`UPLOAD_NAME_CHARS` characters; ``default`` if nothing is
    left (:func:`controller.text.shown`)."""
    return shown(filename or "", UPLOAD_NAME_CHARS) or default
