"""The Stage-1 contract (`Pointer`) and the fan-out every pointer shares.

A pointer is asked for the parts (``objects``) on all three images and for the places parts go
(``locations``) on ``current`` and ``goal`` only: the object image shows the parts alone on a neutral
background. The three images are pointed at concurrently. Each backend only says, per image, which
pixels it read for which asked name; `point_images` keeps the first candidate inside the image for each
name, rejects the rest, and records every name left without a point in `PointingResult.missing`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from skillpoint.errors import ConfigError
from skillpoint.types import IMAGE_NAMES, ImageName, ModelCall, Point, PointingResult, SceneImages


@runtime_checkable
class Pointer(Protocol):
    """Stage 1: find the named parts and places on the three images."""

    def point(self, images: SceneImages, objects: Sequence[str], locations: Sequence[str]) -> PointingResult:
        """Points in original-image pixels, labelled with the names asked for.

        Args:
            images: the object, current and goal images.
            objects: part names, asked on all three images.
            locations: place names, asked on the current and goal images.
        """
        ...


@dataclass(frozen=True)
class ImagePoints:
    """What a backend read on one image.

    Attributes:
        found: asked name -> candidate pixels (u, v), best first; names it could not find are absent.
        calls: the model calls it made for this image.
    """

    found: Mapping[str, Sequence[tuple[float, float]]] = field(default_factory=dict)
    calls: tuple[ModelCall, ...] = ()


PointImageFn = Callable[[ImageName, np.ndarray, tuple[str, ...]], ImagePoints]
"""A backend's per-image step: (image name, (H, W, 3) pixels, names to find) -> what it found."""


def names_for_image(image: ImageName, objects: Sequence[str], locations: Sequence[str]) -> tuple[str, ...]:
    """The names asked on one image: objects everywhere, locations not on the object image."""
    return tuple(objects) if image == "object" else (*objects, *locations)


def check_names(objects: Sequence[str], locations: Sequence[str]) -> None:
    """Reject empty, duplicate or shared names (each label must say what kind of marker it is).

    Raises:
        ConfigError: with the offending names.
    """
    names = [*objects, *locations]
    if not objects:
        raise ConfigError("no objects to point at; give the part names (e.g. 'large gear')")
    if any(not n.strip() for n in names):
        raise ConfigError(f"names must not be empty: objects={list(objects)}, locations={list(locations)}")
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ConfigError(f"names must be unique across objects and locations; repeated: {dupes}")


def inside(u: float, v: float, width: int, height: int) -> bool:
    """Whether a pixel lies on the image (centres 0..W-1 with half-pixel edges)."""
    return math.isfinite(u) and math.isfinite(v) and -0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5


def point_images(
    images: SceneImages,
    objects: Sequence[str],
    locations: Sequence[str],
    point_image: PointImageFn,
    max_workers: int = 3,
) -> PointingResult:
    """Run a backend on the three images concurrently and assemble the `PointingResult`.

    Points come in image order (object, current, goal), then in the order the names were asked.

    Args:
        images: the three images.
        objects: part names.
        locations: place names.
        point_image: the backend's per-image step; errors other than "not found" propagate.
        max_workers: threads (1 runs the images one after another).
    """
    check_names(objects, locations)
    with ThreadPoolExecutor(max_workers=max(1, max_workers), thread_name_prefix="pointer") as pool:
        futures = {
            name: pool.submit(
                point_image, name, images.images[name], names_for_image(name, objects, locations)
            )
            for name in IMAGE_NAMES
        }
        found = {name: f.result() for name, f in futures.items()}
    points: list[Point] = []
    missing: list[tuple[ImageName, str]] = []
    calls: list[ModelCall] = []
    for image in IMAGE_NAMES:
        height, width = images.images[image].shape[:2]
        result = found[image]
        for label in names_for_image(image, objects, locations):
            hit = next(((u, v) for u, v in result.found.get(label, ()) if inside(u, v, width, height)), None)
            if hit is None:
                missing.append((image, label))
            else:
                points.append(Point(image=image, label=label, u=float(hit[0]), v=float(hit[1])))
        calls.extend(result.calls)
    return PointingResult(points=tuple(points), missing=tuple(missing), calls=tuple(calls))


def normalise_label(text: str) -> str:
    """A label for matching a model's wording to an asked name (case, spaces, a leading "the")."""
    words = text.casefold().replace("_", " ").replace("-", " ").split()
    if words and words[0] == "the":
        words = words[1:]
    return " ".join(words)
