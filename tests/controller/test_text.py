"""Text people read and match by eye (controller/text.py), over the whole of Unicode: an id or a
name is taken only if every character shows as itself, and then in its canonical form, so two
that look the same are the same; a label is cleaned to that."""

from __future__ import annotations

import unicodedata

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import BaseModel, ValidationError

from controller.errors import PlanError
from controller.plans.model import validate_plan_data
from controller.text import (
    HIDDEN_CATEGORIES,
    CanonicalVisibleId,
    VisibleId,
    VisibleName,
    escaped,
    shown,
)

ANY_TEXT = st.text(st.characters(codec=None, exclude_categories=()), max_size=30)
"""Every code point, surrogates, private use and unassigned ones included."""


def hidden(c: str, in_id: bool) -> bool:
    cat = unicodedata.category(c)
    return cat in HIDDEN_CATEGORIES or (in_id and cat == "Zs" and c != " ")


class Ids(BaseModel):
    id: VisibleId
    name: VisibleName
    exact: CanonicalVisibleId


@given(ANY_TEXT)
def test_an_id_is_taken_exactly_when_every_character_shows_and_then_canonical(text: str) -> None:
    nfc = unicodedata.normalize("NFC", text)
    try:
        got = Ids(id=text, name="n", exact="e").id
    except ValidationError as exc:
        assert any(hidden(c, True) for c in nfc), text
        bad = next(c for c in nfc if hidden(c, True))
        assert f"U+{ord(bad):04X}" in str(exc)  # names the character, so it can be found
        return
    assert not any(hidden(c, True) for c in nfc), text
    assert got == nfc and unicodedata.is_normalized("NFC", got)


@given(ANY_TEXT)
def test_a_name_may_hold_any_space_but_nothing_hidden(text: str) -> None:
    nfc = unicodedata.normalize("NFC", text)
    try:
        got = Ids(id="i", name=text, exact="e").name
    except ValidationError:
        assert any(hidden(c, False) for c in nfc), text
        return
    assert got == nfc


@given(ANY_TEXT)
def test_a_commands_id_is_taken_only_as_it_is(text: str) -> None:
    """The controller's start: what the console shows and what the rig reports are one string,
    so an id not already canonical is refused, not changed."""
    try:
        got = Ids(id="i", name="n", exact=text).exact
    except ValidationError:
        nfc = unicodedata.normalize("NFC", text)
        assert nfc != text or any(hidden(c, True) for c in nfc)
        return
    assert got == text


@given(ANY_TEXT, st.integers(1, 40))
def test_a_label_is_cleaned_to_what_shows_within_its_length(text: str, limit: int) -> None:
    out = shown(text, limit)
    assert len(out) <= limit and out == out.strip()
    assert not any(hidden(c, True) for c in out), out
    assert unicodedata.is_normalized("NFC", out)
    assert shown(out, limit) == out  # cleaning a clean label changes nothing


@given(ANY_TEXT)
def test_escaped_text_shows_every_character(text: str) -> None:
    out = escaped(text)
    assert not any(hidden(c, True) for c in out)
    if not any(hidden(c, True) for c in text):
        assert out == text


@pytest.mark.parametrize(
    ("ids", "says"),
    [
        (("1", "1\u200b"), "U+200B (ZERO WIDTH SPACE)"),
        (("A\u202eB",), "U+202E (RIGHT-TO-LEFT OVERRIDE)"),
        (("1\u00a02",), "U+00A0 (NO-BREAK SPACE)"),
        (("x\ufeff",), "U+FEFF (ZERO WIDTH NO-BREAK SPACE)"),
        (
            ("Caf\u00e9", "Cafe\u0301"),
            "duplicate id: hole #2 in the file repeats the id of hole #1",
        ),
    ],
)
def test_a_plan_with_ids_that_look_alike_or_hide_characters_is_refused(
    ids: tuple[str, ...], says: str
) -> None:
    holes = [{"id": i, "collar": [10.0, k, 2.0], "toe": [14.0, k, 2.0]} for k, i in enumerate(ids)]
    with pytest.raises(PlanError) as exc:
        validate_plan_data({"frame": "rig", "holes": holes}, "p.json")
    assert says in str(exc.value)
    assert all(not hidden(c, True) for c in str(exc.value).replace("\n", " ")), str(exc.value)


def test_a_plan_keeps_its_ids_in_canonical_form() -> None:
    plan = validate_plan_data(
        {"frame": "rig", "holes": [{"id": "Cafe\u0301", "collar": [10, 0, 2], "toe": [14, 0, 2]}]},
        "p.json",
    )
    assert plan.holes[0].id == "Caf\u00e9"
