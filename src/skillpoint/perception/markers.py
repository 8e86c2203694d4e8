"""Visual marking (Set-of-Mark style): numbered markers drawn at the Stage-1 points. Pure functions.

Each point becomes a marker with one id in a single id space across the three images (assigned in
point order, so the same points give the same ids). A marker is a dot at the exact pixel (the kind's
colour inside a black ring and a white halo, visible on light and dark backgrounds) and a number in a
box beside it, joined by a leader line. Objects (parts) are yellow, locations (places) are cyan.
Number boxes are kept inside the image, never over a dot where one of the positions tried is free
(`layout_labels`), and apart from other boxes where possible. Same input, same pixels.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from skillpoint.perception.pointing import inside
from skillpoint.primitives import MarkerKind
from skillpoint.types import IMAGE_NAMES, ImageName, MarkedScene, Marker, PointingResult, SceneImages

RGB = tuple[int, int, int]
Box = tuple[int, int, int, int]  # x0, y0, x1, y1 (inclusive-exclusive)


@dataclass(frozen=True)
class MarkerStyle:
    """How markers look.

    Attributes:
        font_frac: height of the numbers as a fraction of the image's shorter side.
        min_font_px: the smallest number height, pixels.
        object_rgb: fill of object markers.
        location_rgb: fill of location markers.
        ink_rgb: numbers, rings and box borders.
        halo_rgb: the outer halo that separates a marker from a dark background.
        start_id: the first id.
    """

    font_frac: float = 0.045
    min_font_px: int = 12
    object_rgb: RGB = (255, 221, 0)
    location_rgb: RGB = (0, 210, 255)
    ink_rgb: RGB = (0, 0, 0)
    halo_rgb: RGB = (255, 255, 255)
    start_id: int = 1

    def __post_init__(self) -> None:
        if not 0.0 < self.font_frac < 0.5:
            raise ValueError(f"font_frac must be in (0, 0.5), got {self.font_frac}")
        if self.min_font_px < 6:
            raise ValueError(f"min_font_px must be >= 6, got {self.min_font_px}")
        if self.start_id < 0:
            raise ValueError(f"start_id must be >= 0, got {self.start_id}")

    def font_px(self, width: int, height: int) -> int:
        """Number height for an image size."""
        return max(self.min_font_px, round(self.font_frac * min(width, height)))


def assign_markers(
    result: PointingResult, objects: Sequence[str], locations: Sequence[str], start_id: int = 1
) -> tuple[Marker, ...]:
    """The marker table: one id per point, in point order, with its kind from the name lists.

    Raises:
        ValueError: a point's label is in neither list, or in both.
    """
    objs, locs = set(objects), set(locations)
    markers = []
    for i, p in enumerate(result.points):
        if (p.label in objs) == (p.label in locs):
            raise ValueError(f"label {p.label!r} must be in exactly one of objects / locations")
        kind: MarkerKind = "object" if p.label in objs else "location"
        markers.append(Marker(id=start_id + i, image=p.image, label=p.label, u=p.u, v=p.v, kind=kind))
    return tuple(markers)


@functools.lru_cache(maxsize=32)
def _font(size_px: int) -> Any:
    """Pillow's bundled scalable font (FreeType; Pillow >= 10.1), so no font file is needed offline."""
    from PIL import ImageFont

    return ImageFont.load_default(size=size_px)


def _overlap(a: Box, b: Box) -> int:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return max(0, w) * max(0, h)


def _clamp(box: Box, width: int, height: int) -> Box:
    w, h = box[2] - box[0], box[3] - box[1]
    x0 = min(max(0, box[0]), max(0, width - w))
    y0 = min(max(0, box[1]), max(0, height - h))
    return x0, y0, x0 + w, y0 + h


_DIRECTIONS = ((1, -1), (-1, -1), (1, 1), (-1, 1), (1, 0), (-1, 0), (0, -1), (0, 1))
"""(x, y) sign of each label position around its dot: NE, NW, SE, SW, E, W, N, S (image y points down)."""

LABEL_RINGS = 3
"""Distances tried, nearest first: ``gap`` from the dot, then one and two box sizes further out."""


def _keep_out(u: float, v: float, gap: int) -> Box:
    """The square around a dot that no label may cover: the pixels within ``gap - 1`` of the point.

    A drawn dot reaches ``gap - 2``; a box at distance ``gap``, where the layout puts it, does not
    touch its own dot's square.
    """
    cu, cv = round(u), round(v)
    return cu - gap + 1, cv - gap + 1, cu + gap, cv + gap


def _start(centre: int, sign: int, size: int, gap: int, ring: int) -> int:
    """Where a box starts along one axis: centred on the dot (sign 0), or after / before it (+1 / -1)."""
    if sign == 0:
        return centre - size // 2
    if sign > 0:
        return centre + gap + ring * size
    return centre - gap - (ring + 1) * size


def layout_labels(
    points: Sequence[tuple[float, float]], sizes: Sequence[tuple[int, int]], width: int, height: int, gap: int
) -> list[Box]:
    """Where each number box goes: inside the image, never over a dot where a free position exists.

    Greedy in input order. Each box tries eight positions around its point (NE, NW, SE, SW, E, W, N,
    S) at distance ``gap``; a position that leaves the image is clamped back in. It takes the one that
    covers the least of every dot's keep-out square (its own included), then the one with the least
    (4 x the area lost to clamping + 2 x the overlap with boxes already placed), then the earliest. If
    none of the eight is free (no dot, no box, no clamping), the same eight are tried one and then two
    box sizes further out (the leader line still joins box and dot), and the best of all tried wins in
    the same order. So a box covers a dot only when all ``8 * LABEL_RINGS`` positions do.

    Args:
        points: (u, v) of each marker.
        sizes: (width, height) of each box.
        width: image width.
        height: image height.
        gap: distance from the point to the nearest box edge, pixels (>= 2).

    Returns:
        One (x0, y0, x1, y1) box per point, inclusive-exclusive, inside the image.
    """
    dots = [_keep_out(u, v, gap) for u, v in points]
    image: Box = (0, 0, width, height)
    placed: list[Box] = []
    for (u, v), (bw, bh) in zip(points, sizes, strict=True):
        cu, cv = round(u), round(v)
        best: tuple[int, int, int, Box] | None = None
        for ring in range(LABEL_RINGS):
            for i, (sx, sy) in enumerate(_DIRECTIONS):
                x0, y0 = _start(cu, sx, bw, gap, ring), _start(cv, sy, bh, gap, ring)
                raw: Box = (x0, y0, x0 + bw, y0 + bh)
                box = _clamp(raw, width, height)
                covered = sum(_overlap(box, dot) for dot in dots)
                cost = (bw * bh - _overlap(raw, image)) * 4 + sum(_overlap(box, b) for b in placed) * 2
                key = (covered, cost, ring * len(_DIRECTIONS) + i)
                if best is None or key < best[:3]:
                    best = (*key, box)
            assert best is not None
            if best[:2] == (0, 0):
                break
        assert best is not None
        placed.append(best[3])
    return placed


def draw_markers(
    image: np.ndarray, markers: Sequence[Marker], style: MarkerStyle | None = None
) -> np.ndarray:
    """A copy of one image with its markers drawn.

    Args:
        image: (H, W, 3) uint8 RGB; not modified.
        markers: the markers on this image.
        style: colours and sizes.

    Returns:
        (H, W, 3) uint8 RGB.
    """
    from PIL import Image, ImageDraw

    style = style or MarkerStyle()
    height, width = image.shape[:2]
    font_px = style.font_px(width, height)
    font = _font(font_px)
    pad = max(2, font_px // 5)
    border = max(1, font_px // 10)
    dot_r = max(3, round(font_px * 0.28))
    gap = dot_r + 2 * border + 2

    texts = [str(m.id) for m in markers]
    sizes = []
    for text in texts:
        x0, y0, x1, y1 = font.getbbox(text)
        sizes.append((x1 - x0 + 2 * (pad + border), y1 - y0 + 2 * (pad + border)))
    boxes = layout_labels([(m.u, m.v) for m in markers], sizes, width, height, gap)

    canvas = Image.fromarray(np.ascontiguousarray(image))
    draw = ImageDraw.Draw(canvas)
    fill_of = {"object": style.object_rgb, "location": style.location_rgb}
    for m, box in zip(markers, boxes, strict=True):  # leader lines under everything
        cu, cv = round(m.u), round(m.v)
        bx, by = min(max(cu, box[0]), box[2] - 1), min(max(cv, box[1]), box[3] - 1)
        draw.line([(cu, cv), (bx, by)], fill=style.halo_rgb, width=3 * border + 2)
        draw.line([(cu, cv), (bx, by)], fill=style.ink_rgb, width=border + 1)
    for m in markers:
        cu, cv = round(m.u), round(m.v)
        for r, colour in (
            (dot_r + 2 * border, style.halo_rgb),
            (dot_r + border, style.ink_rgb),
            (dot_r, fill_of[m.kind]),
        ):
            draw.ellipse([cu - r, cv - r, cu + r, cv + r], fill=colour)
    for m, box, text in zip(markers, boxes, texts, strict=True):
        x0, y0, x1, y1 = box
        draw.rectangle([x0, y0, x1 - 1, y1 - 1], fill=style.halo_rgb)
        draw.rectangle([x0 + border, y0 + border, x1 - 1 - border, y1 - 1 - border], fill=style.ink_rgb)
        draw.rectangle(
            [x0 + 2 * border, y0 + 2 * border, x1 - 1 - 2 * border, y1 - 1 - 2 * border], fill=fill_of[m.kind]
        )
        draw.text(((x0 + x1) / 2, (y0 + y1) / 2), text, fill=style.ink_rgb, font=font, anchor="mm")
    return np.asarray(canvas, dtype=np.uint8).copy()


def mark(
    images: SceneImages,
    result: PointingResult,
    objects: Sequence[str],
    locations: Sequence[str],
    style: MarkerStyle | None = None,
) -> MarkedScene:
    """Draw numbered markers for a Stage-1 result on the three images.

    Args:
        images: the unmarked images.
        result: the points (their order fixes the ids).
        objects: part names (markers of kind ``object``).
        locations: place names (markers of kind ``location``).
        style: colours and sizes.

    Returns:
        The marked images, the marker table (ordered by id) and the source images.

    Raises:
        ValueError: a point lies outside its image or has a label in neither name list.
    """
    style = style or MarkerStyle()
    markers = assign_markers(result, objects, locations, style.start_id)
    drawn: dict[ImageName, np.ndarray] = {}
    for name in IMAGE_NAMES:
        img = images.images[name]
        h, w = img.shape[:2]
        on_image = [m for m in markers if m.image == name]
        for m in on_image:
            if not inside(m.u, m.v, w, h):
                raise ValueError(
                    f"marker {m.id} ({m.label}) at ({m.u:.1f}, {m.v:.1f}) is outside the {w}x{h} image"
                )
        drawn[name] = draw_markers(img, on_image, style)
    return MarkedScene(images=drawn, markers=markers, source=images)
