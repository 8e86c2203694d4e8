"""Locate: a marker's pixel on the current image -> the 3-D point the robot moves to.

``depth`` back-projects the marker pixel with the top-surface depth around it (`depth_locate`). The
simulator's oracle can instead return the true 3-D position of what the marker labels (built in
`skillpoint.stages`, labelled ``true position`` in every table, since no real pointer gets it).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from skillpoint.errors import WorkspaceError
from skillpoint.geometry import surface_depth
from skillpoint.types import Marker, SceneImages

LocateFn = Callable[[Marker, SceneImages], np.ndarray]
"""Marker + the images it was drawn on -> (3,) world point."""


def depth_locate(window_px: int = 6) -> LocateFn:
    """Locate a marker by back-projecting its pixel with the surface depth around it.

    Args:
        window_px: half-size of the window in which the top surface's depth is read.
    """

    def locate(marker: Marker, images: SceneImages) -> np.ndarray:
        if images.depth is None or images.camera is None:
            raise WorkspaceError(
                "the current image has no depth or camera: the marker cannot be located in 3-D"
            )
        try:
            d = surface_depth(images.depth, marker.u, marker.v, window=window_px)
        except ValueError as exc:
            raise WorkspaceError(f"marker {marker.id} ({marker.label}) cannot be located: {exc}") from None
        return images.camera.pixel_to_world((marker.u, marker.v), d)[0]

    return locate
