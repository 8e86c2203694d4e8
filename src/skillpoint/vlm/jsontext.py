"""Finding the JSON values in a model's text: bare, fenced in a Markdown code block, or inside prose.

Each ``{`` (or ``[``) that can start a value starts an attempt to decode one with
`json.JSONDecoder.raw_decode`; a value that decodes is kept and the scan resumes after it. The work is
bounded by the text's length, not by a count of braces: an attempt decodes a window after its opener
that grows (64 characters, then x4) only while the failure could be the window's cut, and failed
attempts are charged the windows they decoded, from a budget of `WORK_PER_CHAR` characters per
character of text (at least `MIN_WORK`). Prose with thousands of ``{...}`` groups costs almost nothing
(an opener that no key can follow is skipped unread); only adversarial input (deep nesting, a dense
run of openers) spends the budget, and then the scan stops with what it found.

JSON has no NaN or infinity, but Python's decoder reads ``NaN``, ``Infinity`` and ``1e999``; here they
read as null, so one bad number spoils only the item that holds it (one point of a list, say).
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

from skillpoint.errors import ModelOutputError

_FENCE = re.compile(r"```(?:json|JSON)?\s*(.*?)```", re.DOTALL)

WORK_PER_CHAR = 32
"""Failed-decoding budget per character of text (characters handed to attempts that failed)."""
MIN_WORK = 65536
"""The budget of a short text."""
_FIRST_WINDOW = 64  # a decision answer fits in three windows (64, 256, 1024)
_CUT_MARGIN = 16  # longer than any JSON literal Python reads ("-Infinity"), so a cut one is not an error


def _finite_or_none(text: str) -> float | None:
    value = float(text)
    return value if math.isfinite(value) else None


_DECODER = json.JSONDecoder(parse_constant=lambda _name: None, parse_float=_finite_or_none)


def _decode_at(text: str, i: int, budget: list[int]) -> tuple[Any, int] | None:
    """The value starting at ``text[i]`` and its end, or None; failed work is taken from ``budget[0]``.

    It decodes a window of the text, growing it only while the failure could be the window's cut
    (`json.JSONDecodeError` counts the lines before the error, so decoding the whole text from every
    opener would cost the square of its length). A top-level value ends with its closing bracket, so a
    value that decodes in a window is the value the whole text holds there.
    """
    n = len(text)
    size = _FIRST_WINDOW
    while True:
        window = text[i : i + size]
        try:
            value, end = _DECODER.raw_decode(window)
        except json.JSONDecodeError as exc:
            budget[0] -= len(window)
            cut = exc.msg.startswith("Unterminated string") or exc.pos >= len(window) - _CUT_MARGIN
            if not cut or i + size >= n:
                return None
        except (ValueError, RecursionError):  # too deep, or a number too long for int()
            budget[0] -= len(window)
            return None
        else:
            return value, i + end
        size *= 4


_OPENERS = {
    "{": r"\{(?=[ \t\n\r]*[\"}])",  # a key or the end must follow
    "[": r"\[(?=[ \t\n\r]*[\]\[{\"\-0-9tfnNI])",  # a value or the end must follow
}


def _opener_pattern(opening: str) -> re.Pattern[str]:
    """Where a JSON value may start: an opener followed by what can follow it (skips ``{x}`` cheaply)."""
    if not opening or any(c not in _OPENERS for c in opening):
        raise ValueError(f"opening must be made of '{{' and '[', got {opening!r}")
    return re.compile("|".join(_OPENERS[c] for c in opening))


def _scan(text: str, opening: str, budget: list[int]) -> list[Any]:
    """Every top-level value in one text, in order, spending failed-decoding work from ``budget[0]``."""
    values: list[Any] = []
    resume = 0  # openers before this lie inside a value already decoded
    for match in _opener_pattern(opening).finditer(text):
        i = match.start()
        if i < resume:
            continue
        if budget[0] <= 0:
            break
        found = _decode_at(text, i, budget)
        if found is not None:
            values.append(found[0])
            resume = found[1]
    return values


def find_json_values(text: str, opening: str = "{[", prefer_fenced: bool = True) -> list[Any]:
    """Every top-level JSON object or array found in a text, in order.

    Args:
        text: the model's reply.
        opening: the characters that may start a value: ``"{["``, or ``"{"`` for objects only.
        prefer_fenced: when Markdown code fences hold values, return only those (a fenced block is the
            answer; values in the prose around it are examples or asides). False scans the text as one
            (fences are then just text) and returns every value in order.

    Returns:
        The decoded values (possibly empty); NaN and infinities read as None. Never raises for any
        text (`ValueError` only for an ``opening`` other than braces and brackets).
    """
    budget = [max(MIN_WORK, WORK_PER_CHAR * len(text))]
    if prefer_fenced:
        fenced = [v for m in _FENCE.finditer(text) for v in _scan(m.group(1), opening, budget)]
        if fenced:
            return fenced
    return _scan(text, opening, budget)


def find_json_objects(text: str) -> list[dict[str, Any]]:
    """Every JSON object in a text that is not inside another object, in the order written.

    Fences are just text here, and arrays are looked into: ``[{"a": 1}]`` holds ``{"a": 1}``.

    Args:
        text: the model's reply.
    """
    return [v for v in find_json_values(text, opening="{", prefer_fenced=False) if isinstance(v, dict)]


def no_object_message(text: str) -> str:
    """What to tell a model (and the user) whose reply held no JSON object."""
    if not text.strip():
        return "the reply is empty; answer with one JSON object"
    snippet = text.strip().replace("\n", " ")[:160]
    return f"the reply holds no JSON object (it starts: {snippet!r}); answer with one JSON object"


def extract_json_object(text: str) -> dict[str, Any]:
    """The first JSON object in a model's text (the first fenced one when code fences hold one).

    Args:
        text: the reply, e.g. ``'Sure! {"skill": "pick", ...}'`` or a fenced code block.

    Raises:
        ModelOutputError: the text is empty or holds no JSON object; the message quotes its start.
    """
    for value in find_json_values(text, opening="{"):
        if isinstance(value, dict):
            return value
    raise ModelOutputError(no_object_message(text))
