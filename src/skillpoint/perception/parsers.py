"""Parsers for what pointing models write, into pixels of the original image. Pure functions.

Formats:
    ``molmo``: Molmo v1, ``<point x="61.5" y="40.8" alt="cup">cup</point>`` or
        ``<points x1=".." y1=".." x2=".." y2=".." alt="..">..</points>`` (indices may pass 9);
        percent (0-100) of the original width and height.
    ``molmo2``: ``<points coords="1 1 461 527 2 481 521">label</points>``: per image (or frame) its
        1-based index, then per point its index, x and y on a 0-1000 scale; groups of several images
        are separated by tab, ``:``, ``;`` or ``,``.
    ``qwen2.5``: JSON such as ``[{"point_2d": [x, y], "label": ".."}]`` or ``{"bbox_2d": [x1, y1, x2, y2]}``
        (the box centre), in absolute pixels of the model's *resized* input (`qwen25_input_size`).
    ``qwen3``: the same keys on a 0-1000 scale.
    ``json-pixel`` / ``json-1000``: plain JSON points (``point``, ``x``/``y``, ``point_2d``, ``bbox``) in
        original pixels / on a 0-1000 scale.

Continuous image coordinates span the image from edge to edge; pixel centres sit at integers (as in
`skillpoint.geometry`), so a fraction f of the width maps to ``u = f * W - 0.5``.

Every parser returns the points it read, unchecked against the image bounds (the pointer rejects
those outside), and raises only `PointParseError`, when the text holds no point at all (which is how a
model says it cannot find the thing). A point with a coordinate that is not a finite number (``NaN``,
``inf``, ``1e999``, text) is dropped alone; the other points of its list, tag or group are kept.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from skillpoint.errors import PointParseError
from skillpoint.vlm.jsontext import find_json_values

PointFormat = Literal["molmo", "molmo2", "qwen2.5", "qwen3", "json-pixel", "json-1000"]
CoordSpace = Literal["pixel", "resized", "norm1000"]

QWEN25_MIN_PIXELS = 56 * 56
QWEN25_MAX_PIXELS = 28 * 28 * 16384
"""Qwen2.5-VL's released preprocessor settings (what vLLM serves it with)."""


@dataclass(frozen=True)
class ParsedPoint:
    """A point read from a model's text.

    Attributes:
        u: column in original-image pixels.
        v: row in original-image pixels.
        label: the label the model wrote, or None.
        image_index: 0-based index of the image it is on (multi-image formats; 0 otherwise).
    """

    u: float
    v: float
    label: str | None = None
    image_index: int = 0


_TAG = re.compile(r"<(points?|tracks)\b([^>]*?)/?>(?:(.*?)</\1\s*>)?", re.DOTALL | re.IGNORECASE)
_ATTR = re.compile(r'([A-Za-z_][\w-]*)\s*=\s*"([^"]*)"')
_INDEXED = re.compile(r"^x(\d{1,4})$")
_GROUP_SEP = re.compile(r"[\t:;,]")


def _num(text: Any) -> float | None:
    """A finite float from a string or JSON number, else None (never raises)."""
    if isinstance(text, bool):
        return None
    try:
        value = float(text)
    except (TypeError, ValueError, OverflowError):
        return None
    return value if math.isfinite(value) else None


def _from_fraction(fx: float, fy: float, width: int, height: int) -> tuple[float, float]:
    """Continuous fractions of the image extent -> pixel-centre coordinates."""
    return fx * width - 0.5, fy * height - 0.5


def _keep(points: list[ParsedPoint], point: ParsedPoint) -> None:
    """Append a point whose pixel coordinates are finite (a huge value can overflow when scaled)."""
    if math.isfinite(point.u) and math.isfinite(point.v):
        points.append(point)


def _tags(text: str) -> Iterable[tuple[str, dict[str, str], str | None]]:
    for m in _TAG.finditer(text):
        attrs = {k.lower(): v for k, v in _ATTR.findall(m.group(2))}
        inner = (m.group(3) or "").strip() or None
        yield m.group(1).lower(), attrs, attrs.get("alt") or inner


def _none_found(text: str, fmt: str) -> PointParseError:
    snippet = text.strip().replace("\n", " ")[:120]
    return PointParseError(f"no {fmt} point in the reply {snippet!r}")


def parse_molmo(text: str, width: int, height: int) -> list[ParsedPoint]:
    """Molmo v1 ``<point>`` / ``<points>`` tags (percent coordinates) -> original pixels.

    Args:
        text: the model's reply.
        width: original image width in pixels.
        height: original image height in pixels.

    Raises:
        PointParseError: no point in the text.
    """
    points: list[ParsedPoint] = []
    for tag, attrs, label in _tags(text):
        if tag == "point":
            pairs = [(attrs.get("x"), attrs.get("y"))]
        elif tag == "points":
            indices = sorted({int(m.group(1)) for k in attrs if (m := _INDEXED.match(k))})
            pairs = [(attrs.get(f"x{i}"), attrs.get(f"y{i}")) for i in indices]
        else:
            continue
        for xs, ys in pairs:
            x, y = _num(xs), _num(ys)
            if x is None or y is None:
                continue
            u, v = _from_fraction(x / 100.0, y / 100.0, width, height)
            _keep(points, ParsedPoint(u, v, label))
    if not points:
        raise _none_found(text, "Molmo")
    return points


def parse_molmo2(text: str, sizes: Sequence[tuple[int, int]]) -> list[ParsedPoint]:
    """Molmo2 ``coords="<image> <idx> <x> <y> ..."`` tags (0-1000 scale) -> original pixels.

    Args:
        text: the model's reply.
        sizes: (width, height) of each image given to the model, in order; points on an image index
            past the end are dropped.

    Raises:
        PointParseError: no point in the text.
    """
    points: list[ParsedPoint] = []
    for _tag, attrs, label in _tags(text):
        coords = attrs.get("coords")
        if not coords:
            continue
        for group in _GROUP_SEP.split(coords):
            tokens = group.split()
            image = _num(tokens[0]) if len(tokens) >= 4 else None
            if image is None or image != int(image) or not 1 <= image <= len(sizes):
                continue
            width, height = sizes[int(image) - 1]
            rest = [_num(t) for t in tokens[1:]]
            for k in range(0, len(rest) - 2, 3):  # (index, x, y) per point; a bad one drops only itself
                x, y = rest[k + 1], rest[k + 2]
                if x is None or y is None:
                    continue
                u, v = _from_fraction(x / 1000.0, y / 1000.0, width, height)
                _keep(points, ParsedPoint(u, v, label, int(image) - 1))
    if not points:
        raise _none_found(text, "Molmo2")
    return points


def qwen25_input_size(
    width: int,
    height: int,
    factor: int = 28,
    min_pixels: int = QWEN25_MIN_PIXELS,
    max_pixels: int = QWEN25_MAX_PIXELS,
) -> tuple[int, int]:
    """The (width, height) Qwen2.5-VL resizes an image to before the model sees it.

    Its processor's ``smart_resize``: both sides multiples of ``factor``, the aspect ratio kept, the
    pixel count within [min_pixels, max_pixels].
    """
    h_bar = max(factor, round(height / factor) * factor)
    w_bar = max(factor, round(width / factor) * factor)
    if h_bar * w_bar > max_pixels:
        beta = math.sqrt((height * width) / max_pixels)
        h_bar = max(factor, math.floor(height / beta / factor) * factor)
        w_bar = max(factor, math.floor(width / beta / factor) * factor)
    elif h_bar * w_bar < min_pixels:
        beta = math.sqrt(min_pixels / (height * width))
        h_bar = math.ceil(height * beta / factor) * factor
        w_bar = math.ceil(width * beta / factor) * factor
    return w_bar, h_bar


def _json_items(value: Any) -> Iterable[Any]:
    """Point-like items inside decoded JSON: lists are flattened, ``{"points": [...]}`` unwrapped."""
    if isinstance(value, list):
        if len(value) == 2 and all(_num(x) is not None for x in value):
            yield value
            return
        for item in value:
            yield from _json_items(item)
    elif isinstance(value, dict):
        inner = next(
            (value[k] for k in ("points", "objects", "results") if isinstance(value.get(k), list)), None
        )
        if inner is not None:
            yield from _json_items(inner)
        else:
            yield value


def _xy(item: Any) -> tuple[float, float] | None:
    """The (x, y) an item gives: a point, an x/y pair, or a box centre."""
    if isinstance(item, list):
        nums = [_num(x) for x in item]
        return (nums[0], nums[1]) if len(nums) == 2 and None not in nums else None  # type: ignore[return-value]
    if not isinstance(item, Mapping):
        return None
    for key in ("point_2d", "point", "coordinates", "coords", "position"):
        p = item.get(key)
        if isinstance(p, list) and len(p) == 2:
            x, y = _num(p[0]), _num(p[1])
            if x is not None and y is not None:
                return x, y
    x, y = _num(item.get("x")), _num(item.get("y"))
    if x is not None and y is not None:
        return x, y
    for key in ("bbox_2d", "bbox", "box"):
        b = item.get(key)
        if isinstance(b, list) and len(b) == 4:
            nums = [_num(c) for c in b]
            if None not in nums:
                x1, y1, x2, y2 = nums  # type: ignore[misc]
                return (x1 + x2) / 2.0, (y1 + y2) / 2.0
    return None


def _label(item: Any) -> str | None:
    if isinstance(item, Mapping):
        for key in ("label", "name", "object", "alt"):
            if isinstance(item.get(key), str):
                return item[key]
    return None


def parse_json_points(
    text: str,
    width: int,
    height: int,
    space: CoordSpace = "pixel",
    input_size: tuple[int, int] | None = None,
) -> list[ParsedPoint]:
    """JSON points (Qwen's ``point_2d`` / ``bbox_2d`` and plain ``x``/``y`` forms) -> original pixels.

    Args:
        text: the model's reply (bare JSON, fenced, or inside prose).
        width: original image width.
        height: original image height.
        space: ``pixel`` (original pixels), ``resized`` (pixels of ``input_size``), ``norm1000``.
        input_size: (width, height) of the model's input, for ``resized``.

    Raises:
        PointParseError: no point in the text.
    """
    if space == "resized" and not input_size:
        raise ValueError("space='resized' needs the model's input_size")
    points: list[ParsedPoint] = []
    for value in find_json_values(text):
        for item in _json_items(value):
            xy = _xy(item)
            if xy is None:
                continue
            x, y = xy
            if space == "pixel":
                u, v = x, y
            elif space == "norm1000":
                u, v = _from_fraction(x / 1000.0, y / 1000.0, width, height)
            else:
                in_w, in_h = input_size  # type: ignore[misc]
                u, v = (x + 0.5) * width / in_w - 0.5, (y + 0.5) * height / in_h - 0.5
            _keep(points, ParsedPoint(u, v, _label(item)))
    if not points:
        raise _none_found(text, "JSON")
    return points


def parse_qwen25(
    text: str,
    width: int,
    height: int,
    min_pixels: int = QWEN25_MIN_PIXELS,
    max_pixels: int = QWEN25_MAX_PIXELS,
) -> list[ParsedPoint]:
    """Qwen2.5-VL points or boxes (absolute pixels of the resized input) -> original pixels."""
    size = qwen25_input_size(width, height, min_pixels=min_pixels, max_pixels=max_pixels)
    return parse_json_points(text, width, height, "resized", size)


def parse_qwen3(text: str, width: int, height: int) -> list[ParsedPoint]:
    """Qwen3-VL points or boxes (0-1000 scale) -> original pixels."""
    return parse_json_points(text, width, height, "norm1000")


PARSERS: dict[PointFormat, Callable[[str, int, int], list[ParsedPoint]]] = {
    "molmo": parse_molmo,
    "molmo2": lambda text, w, h: parse_molmo2(text, [(w, h)]),
    "qwen2.5": parse_qwen25,
    "qwen3": parse_qwen3,
    "json-pixel": lambda text, w, h: parse_json_points(text, w, h, "pixel"),
    "json-1000": lambda text, w, h: parse_json_points(text, w, h, "norm1000"),
}
"""Single-image parsers by format: ``(text, width, height) -> points``."""


def get_parser(fmt: str) -> Callable[[str, int, int], list[ParsedPoint]]:
    """The parser for a format; `ValueError` listing the valid formats otherwise."""
    try:
        return PARSERS[fmt]  # type: ignore[index]
    except KeyError:
        raise ValueError(f"unknown point format {fmt!r}; valid: {', '.join(PARSERS)}") from None
