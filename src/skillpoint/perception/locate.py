"""Locate: a marker on the current image -> the 3-D point the robot moves to.

``depth`` back-projects the marker pixel with the top-surface depth around it (`depth_locate`).
``segment`` finds the object the marker stands for in the depth image and returns the centre of its
top (`segment_locate`), which holds up when a pointer's pixel is anywhere on the part, or beside it.
The simulator's oracle can instead return the true 3-D position of what the marker labels (built in
`skillpoint.stages`, labelled ``true position`` in every table, since no real pointer gets it).

A locate function takes the marker and the marked scene it belongs to (``scene.source`` holds the
unmarked images, the current image's depth and its camera).
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from skillpoint.errors import WorkspaceError
from skillpoint.geometry import CameraModel, surface_depth
from skillpoint.types import MarkedScene, Marker, SceneImages

LocateFn = Callable[[Marker, MarkedScene], np.ndarray]
"""Marker + the marked scene it was drawn on -> (3,) world point."""


def _source(scene: MarkedScene) -> SceneImages:
    if scene.source is None or scene.source.depth is None or scene.source.camera is None:
        raise WorkspaceError("the current image has no depth or camera: the marker cannot be located in 3-D")
    return scene.source


def depth_locate(window_px: int = 6) -> LocateFn:
    """Locate a marker by back-projecting its pixel with the surface depth around it.

    Args:
        window_px: half-size of the window in which the top surface's depth is read.
    """

    def locate(marker: Marker, scene: MarkedScene) -> np.ndarray:
        images = _source(scene)
        assert images.depth is not None and images.camera is not None
        try:
            d = surface_depth(images.depth, marker.u, marker.v, window=window_px)
        except ValueError as exc:
            raise WorkspaceError(f"marker {marker.id} ({marker.label}) cannot be located: {exc}") from None
        return images.camera.pixel_to_world((marker.u, marker.v), d)[0]

    return locate


@dataclass(frozen=True)
class SegmentConfig:
    """How `segment_locate` finds the objects of the current image in its depth.

    Attributes:
        cell_m: side of a height-map cell, metres.
        floor_m: side of the square that the local floor is opened with: wider than the largest part
            (a 60 mm gear), narrower than the base plate, so parts stand out and the plate does not.
        raise_m: a cell is part of an object when it is this much above the local floor.
        top_band_m: the object's top surface is the part of it within this of its highest point (a
            gear's hub top, a shaft's tip); its point is the centre of that top, unbiased by the sides
            the camera sees.
        snap_px: how far (image pixels at 512 px wide, scaled) a marker may be from the object it is
            matched to; a marker farther than that from every object is located by its depth alone.
        max_height_m: points higher than this are not parts on the cell (the robot's own gripper,
            parked above the plate, and what it holds): they are left out of the height map, so the
            robot neither hides nor joins the parts below it.
    """

    cell_m: float = 0.001
    floor_m: float = 0.07
    raise_m: float = 0.003
    top_band_m: float = 0.003
    snap_px: float = 90.0
    max_height_m: float = 0.08

    def __post_init__(self) -> None:
        if not (0 < self.cell_m <= 0.005 and self.floor_m > 0 and self.raise_m > 0 and self.snap_px > 0):
            raise ValueError(f"inconsistent segment settings: {self}")


@dataclass(eq=False)
class SceneObjects:
    """The raised objects of one depth image (the result of `find_objects`).

    Attributes:
        pixels: object index -> (K, 2) pixel (u, v) coordinates that see it.
        points: object index -> (3,) the centre of its top surface, world metres.
    """

    pixels: list[np.ndarray] = field(default_factory=list)
    points: list[np.ndarray] = field(default_factory=list)

    def distances(self, u: float, v: float) -> np.ndarray:
        """(N,) pixel distance from (u, v) to the nearest pixel of each object."""
        return np.array([np.hypot(p[:, 0] - u, p[:, 1] - v).min() for p in self.pixels])


def find_objects(depth: np.ndarray, camera: CameraModel, config: SegmentConfig | None = None) -> SceneObjects:
    """The objects standing on the table or the plate, from one depth image (no colour, no simulator).

    The pixels are back-projected into a top-down height map (1 mm cells, Transporter-style); the
    floor under the parts is removed with a morphological opening wider than any part (a white
    top-hat); connected raised cells are one object. An object's point is the centroid of the convex
    hull of its top band (a gear's hub top, a shaft's tip: the hull fills what the camera cannot see
    of it) at the band's height.
    """
    from scipy import ndimage
    from scipy.spatial import ConvexHull, QhullError

    cfg = config or SegmentConfig()
    h, w = depth.shape
    vv, uu = np.mgrid[:h, :w]
    d = depth.ravel()
    ok = np.isfinite(d) & (d > 0) & (d < 10.0)
    uv = np.stack([uu.ravel()[ok], vv.ravel()[ok]], axis=1).astype(np.float64)  # (N, 2)
    pts = camera.pixel_to_world(uv, d[ok])  # (N, 3) world points
    near = (np.abs(pts[:, 0]) < 1.0) & (np.abs(pts[:, 1]) < 1.0)
    near &= (pts[:, 2] > -0.2) & (pts[:, 2] <= cfg.max_height_m)
    uv, pts = uv[near], pts[near]
    if len(pts) == 0:
        return SceneObjects()
    origin = pts[:, :2].min(axis=0) - cfg.floor_m
    ij = np.floor((pts[:, :2] - origin) / cfg.cell_m).astype(int)  # (N, 2) height-map cells
    shape = tuple(ij.max(axis=0) + 1 + round(cfg.floor_m / cfg.cell_m))
    height = np.full(shape, -np.inf)
    np.maximum.at(height, (ij[:, 0], ij[:, 1]), pts[:, 2])  # the top surface per cell
    seen = np.isfinite(height)
    # cells nobody sees (behind a part, off the image) take their nearest seen cell's height
    nearest = ndimage.distance_transform_edt(~seen, return_distances=False, return_indices=True)
    filled = height[tuple(nearest)]
    k = max(3, round(cfg.floor_m / cfg.cell_m))
    floor = ndimage.grey_opening(filled, size=(k, k))  # the table or plate under the parts
    raised = seen & (filled - floor > cfg.raise_m)
    # a part's own hub can hide a strip of its disc: close small gaps before splitting into objects
    joined = ndimage.binary_closing(raised, structure=np.ones((5, 5))) | raised
    labels, count = ndimage.label(joined, structure=np.ones((3, 3)))
    # the plate's front face, seen edge-on, raises a strip a cell or two wide in front of it; every
    # part holds a 5 mm square (a shaft is 9 mm across), so an object without one is dropped
    solid = ndimage.binary_erosion(joined, structure=np.ones((5, 5)))
    keep = np.zeros(count + 1, bool)
    keep[np.unique(labels[solid])] = True
    pixel_label = np.where(raised[ij[:, 0], ij[:, 1]], labels[ij[:, 0], ij[:, 1]], 0)  # (N,)
    out = SceneObjects()
    for obj in range(1, count + 1):
        region = (labels == obj) & raised
        mine = pixel_label == obj
        if not keep[obj] or region.sum() < 4 or not mine.any():
            continue
        top = float(np.percentile(height[region], 98))
        band = np.argwhere(region & (height >= top - cfg.top_band_m)) + 0.5  # (K, 2) cell centres
        try:
            hull = ConvexHull(band)
            centre = _polygon_centroid(band[hull.vertices])
        except (QhullError, ValueError):  # a band of one row or column of cells
            centre = band.mean(axis=0)
        xy = origin + centre * cfg.cell_m
        out.pixels.append(uv[mine])
        out.points.append(np.array([xy[0], xy[1], top]))
    return out


def match_markers(markers: list[Marker], objects: SceneObjects, max_px: float) -> dict[int, int]:
    """Marker id -> object index: a joint minimum-distance assignment, one object per marker.

    A marker is left out when its assigned object is farther than ``max_px``. Jointly, a pixel that
    strayed towards a neighbour's object does not take it from the neighbour's own marker.
    """
    from scipy.optimize import linear_sum_assignment

    if not markers or not objects.points:
        return {}
    cost = np.stack([objects.distances(m.u, m.v) for m in markers])  # (M, N)
    blocked = 1e6
    cost = np.where(cost <= max_px, cost, blocked)
    # every marker may also stay unmatched, at a cost higher than any allowed match
    cost = np.concatenate([cost, np.full((len(markers), len(markers)), 4 * max_px)], axis=1)
    rows, cols = linear_sum_assignment(cost)
    return {
        markers[r].id: int(c)
        for r, c in zip(rows, cols, strict=True)
        if c < len(objects.points) and cost[r, c] < blocked
    }


def segment_locate(config: SegmentConfig | None = None, window_px: int = 6) -> LocateFn:
    """Locate a marker at the centre of the top of the object it stands for.

    The current image's objects are found in its depth (`find_objects`, once per scene); the markers
    of the marker's kind on the current image (all parts, or all locations) are matched to them
    jointly (`match_markers`), so a point anywhere on a part, or beside it, gives that part's
    centre, and a point that strayed towards a neighbour does not take the neighbour. A marker
    matched to no object (a free spot on the table) is located by its depth alone, like
    `depth_locate`. Only the depth image and the camera are read: what an RGB-D robot has.

    Args:
        config: the height-map settings.
        window_px: half-size of the window the fall-back depth is read in.
    """
    cfg = config or SegmentConfig()
    fallback = depth_locate(window_px)
    cache: weakref.WeakKeyDictionary[MarkedScene, tuple[SceneObjects, dict[str, dict[int, int]]]]
    cache = weakref.WeakKeyDictionary()  # per scene, found once

    def locate(marker: Marker, scene: MarkedScene) -> np.ndarray:
        images = _source(scene)
        assert images.depth is not None and images.camera is not None
        key = scene
        if key not in cache:
            objects = find_objects(images.depth, images.camera, cfg)
            max_px = cfg.snap_px * images.depth.shape[1] / 512
            current = scene.in_image("current")
            matches = {
                kind: match_markers([m for m in current if m.kind == kind], objects, max_px)
                for kind in ("object", "location")
            }
            cache[key] = (objects, matches)
        objects, matches = cache[key]
        index = matches[marker.kind].get(marker.id)
        return fallback(marker, scene) if index is None else objects.points[index].copy()

    return locate


def _polygon_centroid(vertices: np.ndarray) -> np.ndarray:
    """Area centroid of a simple polygon given by its (V, 2) vertices in order."""
    x, y = vertices[:, 0], vertices[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    if abs(area) < 1e-12:
        return vertices.mean(axis=0)
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6 * area)
