"""Locate: a marker's pixel on the current image -> the 3-D point the robot moves to.

``depth`` back-projects the marker pixel with the top-surface depth around it (`depth_locate`).
``segment`` finds the object the pixel lands on in the depth image and returns its centre and top
(`segment_locate`), which holds up when a pointer's pixel is off the part's centre or off the part.
The simulator's oracle can instead return the true 3-D position of what the marker labels (built in
`skillpoint.stages`, labelled ``true position`` in every table, since no real pointer gets it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from skillpoint.errors import WorkspaceError
from skillpoint.geometry import CameraModel, surface_depth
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


@dataclass(frozen=True)
class SegmentConfig:
    """How `segment_locate` finds the object a marker lands on in the depth image.

    Attributes:
        cell_m: side of a height-map cell, metres.
        window_m: half-size of the region around the marker's first 3-D point that is searched.
        floor_m: side of the square that the local floor is opened with: wider than the largest part
            (a 60 mm gear), narrower than the base plate, so parts stand out and the plate does not.
        raise_m: a cell is part of an object when it is this much above the local floor.
        snap_px: the object may be this far from the marker in the image (a point that missed it), at
            512 px (scaled with the image width).
        top_band_m: the object's top surface is the part of it within this of its highest point (a
            gear's hub top, a shaft's tip): the point is its centre, unbiased by the sides the camera
            sees.
        pixel_radius: image pixels around the marker that are back-projected (at 512 px; scaled).
    """

    cell_m: float = 0.001
    floor_m: float = 0.07
    raise_m: float = 0.003
    snap_px: float = 40.0
    top_band_m: float = 0.003
    pixel_radius: int = 110

    def __post_init__(self) -> None:
        if not (0 < self.cell_m <= 0.005 and self.snap_px > 0 and self.floor_m > 0 and self.top_band_m > 0):
            raise ValueError(f"inconsistent segment settings: {self}")


def segment_locate(config: SegmentConfig | None = None, window_px: int = 6) -> LocateFn:
    """Locate a marker at the centre and top of the object its pixel lands on (or next to).

    A pointer's pixel can land anywhere on a part, or just beside it (a shaft is 9 px wide on the
    512-px scene image; a point that misses it reads the plate, 2 cm lower). The depth image around
    the marker is turned into a top-down height map (Transporter-style, 1 mm cells); the floor under
    the parts (table or plate) is removed with a morphological opening wider than any part (a white
    top-hat); the connected raised region the marker falls in, or the nearest within ``snap_m``, is
    the object. Its point is the centroid of that region's convex hull in x, y (the hull fills what
    the part's own hub hides from the camera) and its top height in z. A marker with no object
    near it (a free spot on the table) is located by its depth alone, like `depth_locate`.

    Only the depth image and the camera are used: this is what an RGB-D robot has, not the simulator.

    Args:
        config: the height-map settings.
        window_px: half-size of the window the fall-back depth is read in.
    """
    cfg = config or SegmentConfig()
    fallback = depth_locate(window_px)

    def locate(marker: Marker, images: SceneImages) -> np.ndarray:
        seed = fallback(marker, images)
        assert images.depth is not None and images.camera is not None
        found = _segment(images.depth, images.camera, marker.u, marker.v, seed, cfg)
        return seed if found is None else found

    return locate


def _segment(
    depth: np.ndarray, camera: CameraModel, u: float, v: float, seed: np.ndarray, cfg: SegmentConfig
) -> np.ndarray | None:
    from scipy import ndimage
    from scipy.spatial import ConvexHull, QhullError

    h, w = depth.shape
    scale = w / 512
    r = max(8, round(cfg.pixel_radius * scale))
    u0, u1 = max(0, round(u) - r), min(w, round(u) + r + 1)
    v0, v1 = max(0, round(v) - r), min(h, round(v) + r + 1)
    vv, uu = np.mgrid[v0:v1, u0:u1]
    d = depth[v0:v1, u0:u1].ravel()
    ok = np.isfinite(d) & (d > 0)
    if not ok.any():
        return None
    uv = np.stack([uu.ravel()[ok], vv.ravel()[ok]], axis=1).astype(np.float64)  # (N, 2)
    pts = camera.pixel_to_world(uv, d[ok])  # (N, 3) world points of the pixels around the marker
    origin = pts[:, :2].min(axis=0) - cfg.floor_m
    ij = np.floor((pts[:, :2] - origin) / cfg.cell_m).astype(int)  # (N, 2) height-map cells
    shape = tuple(ij.max(axis=0) + 1 + round(cfg.floor_m / cfg.cell_m))
    height = np.full(shape, -np.inf)
    np.maximum.at(height, (ij[:, 0], ij[:, 1]), pts[:, 2])  # the top surface per cell
    seen = np.isfinite(height)
    # cells nobody sees (behind a part, outside the window) take their nearest seen cell's height
    nearest = ndimage.distance_transform_edt(~seen, return_distances=False, return_indices=True)
    filled = height[tuple(nearest)]
    k = max(3, round(cfg.floor_m / cfg.cell_m))
    floor = ndimage.grey_opening(filled, size=(k, k))  # the table or plate under the parts
    raised = seen & (filled - floor > cfg.raise_m)
    # a part's own hub can hide a strip of its disc: close small gaps before splitting into objects
    joined = ndimage.binary_closing(raised, structure=np.ones((5, 5))) | raised
    labels, count = ndimage.label(joined, structure=np.ones((3, 3)))
    if count == 0:
        return None
    # the object nearest the marker in the image (a 3-D distance would slide along the ray)
    ids = labels[ij[:, 0], ij[:, 1]]
    on = (ids > 0) & raised[ij[:, 0], ij[:, 1]]
    if not on.any():
        return None
    gap = np.hypot(uv[on, 0] - u, uv[on, 1] - v)
    best = int(np.argmin(gap))
    if gap[best] > cfg.snap_px * scale:
        return None
    region = (labels == ids[on][best]) & raised
    top = float(np.percentile(height[region], 98))
    band = np.argwhere(region & (height >= top - cfg.top_band_m)) + 0.5  # (K, 2) cell centres
    try:
        hull = ConvexHull(band)
        centre = _polygon_centroid(band[hull.vertices])
    except (QhullError, ValueError):  # a band of one row or column of cells
        centre = band.mean(axis=0)
    xy = origin + centre * cfg.cell_m
    return np.array([xy[0], xy[1], top])


def _polygon_centroid(vertices: np.ndarray) -> np.ndarray:
    """Area centroid of a simple polygon given by its (V, 2) vertices in order."""
    x, y = vertices[:, 0], vertices[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    if abs(area) < 1e-12:
        return vertices.mean(axis=0)
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6 * area)
