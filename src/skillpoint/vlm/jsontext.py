"""Finding the JSON value in a model's text: bare, fenced in a Markdown code block, or inside prose."""

from __future__ import annotations

import json
import math
import re
from typing import Any

from skillpoint.errors import ModelOutputError

_FENCE = re.compile(r"```(?:json|JSON)?\s*(.*?)```", re.DOTALL)
_DECODER = json.JSONDecoder()
MAX_ATTEMPTS = 256
"""Decode attempts per text: bounds the work on pathological replies (each attempt may recurse deeply)."""


def _finite(value: Any) -> bool:
    """Whether a decoded JSON value holds no NaN or infinity (Python's json accepts both)."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    return True


def find_json_values(text: str, opening: str = "{[") -> list[Any]:
    """Every top-level JSON object or array found in a text, in order.

    Tries the contents of Markdown code fences first, then scans the whole text: each ``{`` or ``[``
    starts an attempt to decode one value; a value that decodes is kept and the scan resumes after it.
    At most `MAX_ATTEMPTS` starts are tried per chunk.

    Args:
        text: the model's reply.
        opening: the characters that may start a value (``"{"`` for objects only).

    Returns:
        The decoded values (possibly empty). Never raises.
    """
    candidates = [m.group(1) for m in _FENCE.finditer(text)] + [text]
    for chunk in candidates:
        values: list[Any] = []
        i = 0
        attempts = 0
        while i < len(chunk) and attempts < MAX_ATTEMPTS:
            if chunk[i] not in opening:
                i += 1
                continue
            attempts += 1
            try:
                value, end = _DECODER.raw_decode(chunk, i)
            except (ValueError, RecursionError):
                i += 1
                continue
            if _finite(value):
                values.append(value)
            i = max(end, i + 1)
        if values:
            return values
    return []


def extract_json_object(text: str) -> dict[str, Any]:
    """The first JSON object in a model's text.

    Args:
        text: the reply, e.g. ``'Sure! {"skill": "pick", ...}'`` or a fenced code block.

    Raises:
        ModelOutputError: the text is empty or holds no JSON object; the message quotes its start.
    """
    if not text.strip():
        raise ModelOutputError("the reply is empty; answer with one JSON object")
    for value in find_json_values(text, opening="{"):
        if isinstance(value, dict):
            return value
    snippet = text.strip().replace("\n", " ")[:160]
    raise ModelOutputError(
        f"the reply holds no JSON object (it starts: {snippet!r}); answer with one JSON object"
    )
