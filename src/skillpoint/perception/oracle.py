"""The ``oracle`` pointer: ground-truth points (from the simulator, or a scene pack's ``points``).

An honest baseline with no model in it: it returns exactly the pixels it was given, through the same
bounds check and missing-name bookkeeping as the model pointers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from skillpoint.errors import ConfigError
from skillpoint.perception.pointing import ImagePoints, point_images
from skillpoint.types import IMAGE_NAMES, ImageName, PointingResult, SceneImages

PointTable = Mapping[str, Mapping[str, Sequence[float]]]
"""``{image_name: {label: (u, v)}}`` in original-image pixels."""


def check_point_table(points: PointTable) -> dict[str, dict[str, tuple[float, float]]]:
    """A validated copy of a point table.

    Raises:
        ConfigError: an unknown image name, or a point that is not (u, v).
    """
    unknown = sorted(set(points) - set(IMAGE_NAMES))
    if unknown:
        raise ConfigError(f"oracle points name unknown images {unknown}; valid: {list(IMAGE_NAMES)}")
    table: dict[str, dict[str, tuple[float, float]]] = {}
    for image, labels in points.items():
        table[image] = {}
        for label, uv in labels.items():
            if len(uv) != 2:
                raise ConfigError(f"oracle point {image}/{label} must be (u, v), got {list(uv)}")
            table[image][label] = (float(uv[0]), float(uv[1]))
    return table


class OraclePointer:
    """Ground-truth points.

    Args:
        points: the point table, e.g. a scene pack's ``points``; or a callable returning the table
            for the current state (the simulator's ``ground_truth_points``), called once per `point`.
            Images or labels left out are reported missing.
    """

    name = "oracle"

    def __init__(self, points: PointTable | Callable[[], PointTable]) -> None:
        self._source = points if callable(points) else None
        self._fixed = None if callable(points) else check_point_table(points)

    def point(self, images: SceneImages, objects: Sequence[str], locations: Sequence[str]) -> PointingResult:
        """The given points for the asked names (see `skillpoint.perception.Pointer`)."""
        table = self._fixed if self._source is None else check_point_table(self._source())
        assert table is not None

        def point_image(image: ImageName, pixels: np.ndarray, names: tuple[str, ...]) -> ImagePoints:
            known = table.get(image, {})
            return ImagePoints(found={n: [known[n]] for n in names if n in known})

        return point_images(images, objects, locations, point_image, max_workers=1)
