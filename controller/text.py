"""Text that people read and match by eye: hole ids, plan and hole names, user names, file names.

Two strings that look the same must be the same string, and what is shown must be all there is:

- Unicode's canonical form (NFC): ``"é"`` typed as one character or as ``e`` and a combining
  accent is one id, not two holes that look alike;
- no character that shows nothing or moves the text around it: controls (C0, C1, DEL),
  format characters (zero-width spaces and joiners, the byte-order mark, the bidirectional
  overrides that reorder what is read, "Trojan Source"), surrogates, private-use and unassigned
  code points, line and paragraph separators; and in an id, no space but the plain one (a
  no-break space looks like it).

:func:`visible_id` and :func:`visible_name` refuse such text and give the canonical form
(:func:`canonical_visible_id`, for a command, refuses a form that is not canonical too) (an id or a name is identity, and
altering it silently would break the match against the as-drilled survey or IREDES);
:func:`shown` cleans text that is only a label (an upload's file name).
"""

from __future__ import annotations

import unicodedata
from typing import Annotated

from pydantic import AfterValidator
from pydantic_core import PydanticCustomError

NO_CONTROLS = r"^[^\x00-\x1f\x7f-\x9f]*$"
"""The part of the rule a JSON Schema's pattern can say (for the published plan schema); the
validators below say the rest."""
VISIBLE_ID_RULE = (
    "Every character visible: no control, format (zero-width, bidirectional override), "
    "private-use or unassigned character, and no space but the plain one; read in Unicode's "
    "canonical form (NFC), so ids that look the same are the same id."
)

HIDDEN_CATEGORIES = frozenset({"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"})
"""Unicode general categories of characters that show nothing, or not themselves."""


_UNNAMED = {
    "Cc": "a control character",
    "Cs": "a lone surrogate",
    "Co": "a private-use character",
    "Cn": "an unassigned code point",
}


def _hidden(c: str, plain_space_only: bool) -> bool:
    cat = unicodedata.category(c)
    return cat in HIDDEN_CATEGORIES or (plain_space_only and cat == "Zs" and c != " ")


def code_point(c: str) -> str:
    """``U+200B (ZERO WIDTH SPACE)``: a character named so that it can be found."""
    kind = _UNNAMED.get(unicodedata.category(c), "a character without a name")
    return f"U+{ord(c):04X} ({unicodedata.name(c, kind)})"


def escaped(text: str) -> str:
    """``text`` with every hidden character written as ``\\u200b``: safe to show in a message."""

    def one(c: str) -> str:
        if not _hidden(c, True):
            return c
        return f"\\u{ord(c):04x}" if ord(c) < 0x10000 else f"\\U{ord(c):08x}"

    return "".join(one(c) for c in text)


def _visible(text: str, what: str, plain_space_only: bool) -> str:
    nfc = unicodedata.normalize("NFC", text)
    bad = [c for c in nfc if _hidden(c, plain_space_only)]
    if bad:
        raise PydanticCustomError(
            "hidden_character",
            "{what} has {char}, which is not shown as itself: use visible characters"
            + (" and plain spaces" if plain_space_only else ""),
            {"what": what, "char": code_point(bad[0])},
        )
    return nfc


def visible_id(text: str) -> str:
    """An id in canonical form (NFC), or a pydantic error naming the first hidden character."""
    return _visible(text, "the id", plain_space_only=True)


def visible_name(text: str) -> str:
    """A name in canonical form (NFC), or a pydantic error naming the first hidden character."""
    return _visible(text, "the name", plain_space_only=False)


def canonical_visible_id(text: str) -> str:
    """An id taken only as it is, already canonical and visible (a command's: what the console
    shows and what the rig reports must be the same string), or a pydantic error saying why."""
    if visible_id(text) != text:
        raise PydanticCustomError(
            "not_canonical", "the id is not in Unicode's canonical form (NFC)"
        )
    return text


VisibleId = Annotated[str, AfterValidator(visible_id)]
CanonicalVisibleId = Annotated[str, AfterValidator(canonical_visible_id)]
VisibleName = Annotated[str, AfterValidator(visible_name)]


def shown(text: str, limit: int) -> str:
    """A label as it can be shown: NFC, hidden characters dropped, any other space a plain one,
    trimmed to ``limit`` characters."""
    nfc = unicodedata.normalize("NFC", text)
    kept = "".join(
        " " if unicodedata.category(c) == "Zs" else c for c in nfc if not _hidden(c, False)
    )
    return kept.strip()[:limit].strip()
