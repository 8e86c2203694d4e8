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
from dataclasses import dataclass, field, replace

import numpy as np

from skillpoint.cell import Cell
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
        cell_m: side of a height-map cell, metres. The map only splits the scene into objects; each
            object's point is then measured on the full-resolution pixels, so 2 mm cells cost nothing
            in accuracy and a quarter of the work of 1 mm ones.
        max_cell_m: the largest map cell, metres: an image too coarse for ``cell_m`` (one pixel per
            cell at its median depth) gets cells of its pixel footprint, up to this.
        floor_m: side of the square that the local floor is opened with: wider than the largest part
            (a 60 mm gear), narrower than the base plate, so parts stand out and the plate does not.
        raise_m: a cell is part of an object when it is this much above the local floor.
        top_band_m: the object's top surface is the part of it within this of its highest point (a
            gear's hub top, a shaft's tip).
        wall_fraction: an object's axis is the centre of the circle through its outer wall, the points
            between this fraction of its height below the top and the top band (a gear's hub, a
            shaft's side): the camera sees only the near half of a top, whose centre is biased
            towards it, but every visible piece of a round wall lies on the same circle.
        min_area_m2: an object covers at least this much of the map (a shaft is ~60 mm^2).
        min_width_m: and is at least this wide somewhere (a 9 mm shaft: yes; the strip the plate's
            front face raises, or a lone cell: no).
        snap_px: how far (image pixels at 512 px wide, scaled) a marker may be from the object it is
            matched to; a marker farther than that from every object is located by its depth alone.
        max_height_m: points higher than this are not parts on the cell (the robot's own gripper,
            parked above the plate, and what it holds): they are left out of the height map, so the
            robot neither hides nor joins the parts below it.
        min_height_m: points lower than this are not of the cell (under the table: a hole's
            nonsense, a floor far below).
        fixture_radius_m: with the cell's fixtures given (`segment_locate`), a location marker is
            matched only to an object centred within this of a fixture (a shaft, bare or with parts
            on it), never to a part on the table.
        area_m: (x_min, y_min, x_max, y_max) of the work area, world metres: points outside it (the
            room beyond the table) are not mapped (the cell's table, when known).
        noise_1m_m: the camera's stated depth RMS at 1 m, metres (`skillpoint.sensor.DepthNoise`);
            0: an exact camera. With noise, the depth is median-filtered, flying pixels are dropped,
            each map cell takes its median height, and every height threshold below is at least
            ``noise_sigmas`` times the depth's RMS at the cell (`sigma_at`).
        unit_m: the camera's depth unit, metres (its quantisation adds to the RMS).
        noise_sigmas: how many RMS a height must clear to be read as a step (a part above its floor,
            the top band, a flying pixel off its neighbours).
        median_px: side of the median filter a noisy depth image is smoothed with, pixels (odd).
        centre_jump_m: an axis fitted to the wall farther than this from the top's box centre is
            not the part's (a wall of a neighbour in the fit): the top's hull centroid is used.
        circle_residual_m: the wall's points lie on one circle within this (median), metres (at
            least ``noise_sigmas`` RMS with noise).
        circle_radius_m: (lowest, highest) radius of a part's wall, metres.
        snap_to_fixtures: with the cell given, an object standing at a fixture (a shaft, or a part on
            it) is located on the cell file's axis of that shaft, at its seen top: the cell file knows
            where its shafts are better than a depth camera sees a 9 mm shaft.
        lowest_part_m: the height of the cell's lowest part, metres (0: unknown): with noise, an
            object rising less than half of it above the floor beside it is a floor's edge.
    """

    cell_m: float = 0.002
    max_cell_m: float = 0.005
    floor_m: float = 0.07
    raise_m: float = 0.003
    top_band_m: float = 0.003
    wall_fraction: float = 0.45
    min_area_m2: float = 30e-6
    min_width_m: float = 0.0025
    snap_px: float = 90.0
    max_height_m: float = 0.08
    min_height_m: float = -0.2
    fixture_radius_m: float = 0.012
    area_m: tuple[float, float, float, float] = (-1.0, -1.0, 1.0, 1.0)
    noise_1m_m: float = 0.0
    unit_m: float = 0.0
    noise_sigmas: float = 4.0
    median_px: int = 5
    centre_jump_m: float = 0.006
    circle_residual_m: float = 0.0008
    circle_radius_m: tuple[float, float] = (0.002, 0.04)
    snap_to_fixtures: bool = True
    lowest_part_m: float = 0.0

    def __post_init__(self) -> None:
        if not (
            0 < self.cell_m <= self.max_cell_m and self.floor_m > 0 and self.raise_m > 0 and self.snap_px > 0
        ):
            raise ValueError(f"inconsistent segment settings: {self}")
        if not 0.0 < self.wall_fraction < 1.0:
            raise ValueError(f"wall_fraction must be in (0, 1), got {self.wall_fraction}")

    @classmethod
    def for_cell(cls, cell: Cell, **overrides: float) -> SegmentConfig:
        """The settings for ``cell``: its work area, its height cap and its camera's stated noise."""
        noise = cell.camera_noise
        base = {
            "max_height_m": cell.max_part_z_m,
            "area_m": tuple(cell.work_area_m),
            "noise_1m_m": noise.sigma_1m_m,
            "unit_m": noise.unit_m,
            "lowest_part_m": min(p.height_m for p in cell.parts.values()),
        }
        return cls(**{**base, **overrides})

    @property
    def noisy(self) -> bool:
        """The camera's depth has noise (the robust path of `find_objects`)."""
        return self.noise_1m_m > 0 or self.unit_m > 0

    def sigma_at(self, z_m: float, frames: int = 1) -> float:
        """The RMS of a depth at ``z_m`` fused from ``frames`` frames (their median), metres.

        The median of n Gaussian draws has 1.25 / sqrt(n) of one draw's RMS (for n > 2); the
        quantisation's uniform error does not average out of identical steps, so it is kept whole.
        """
        fused = 1.0 if frames <= 2 else 1.25 / float(np.sqrt(frames))
        return float(np.hypot(self.noise_1m_m * z_m**2 * fused, self.unit_m / np.sqrt(12)))

    def step_m(self, floor: float, z_m: float, frames: int = 1) -> float:
        """A height threshold: ``floor`` (the exact camera's), or ``noise_sigmas`` RMS when larger."""
        return max(floor, self.noise_sigmas * self.sigma_at(z_m, frames))


@dataclass(eq=False)
class SceneObjects:
    """The raised objects of one depth image (the result of `find_objects`).

    Attributes:
        pixels: object index -> (K, 2) pixel (u, v) coordinates that see it.
        points: object index -> (3,) the centre of its top: its axis at its highest point, world metres.
        radii: object index -> the radius of the disc with its footprint's area, metres (a gear's tip
            radius, a shaft's radius; what tells the parts apart).
        floors: object index -> the height of the surface it stands on, metres (table or plate).
        clouds: object index -> (K, 3) its full-resolution world points, metres.
        spans: object index -> half its width across the camera's line of sight, metres (the 2.5th
            to 97.5th percentile of its points): depth noise moves points along the camera's rays,
            so across them a noisy shaft is as wide as it is, while its footprint grows.
    """

    pixels: list[np.ndarray] = field(default_factory=list)
    points: list[np.ndarray] = field(default_factory=list)
    radii: list[float] = field(default_factory=list)
    floors: list[float] = field(default_factory=list)
    clouds: list[np.ndarray] = field(default_factory=list)
    spans: list[float] = field(default_factory=list)

    def distances(self, u: float, v: float) -> np.ndarray:
        """(N,) pixel distance from (u, v) to the nearest pixel of each object."""
        return np.array([np.hypot(p[:, 0] - u, p[:, 1] - v).min() for p in self.pixels])


def find_objects(
    depth: np.ndarray, camera: CameraModel, config: SegmentConfig | None = None, frames: int = 1
) -> SceneObjects:
    """The objects standing on the table or the plate, from one depth image (no colour, no simulator).

    1. The pixels, one per map cell, are back-projected into a top-down height map (Transporter-style);
       cells nobody sees take their nearest seen neighbour's height.
    2. The floor under the parts is removed with a morphological opening wider than any part (a
       white top-hat); connected raised cells are one object; specks and thin strips are dropped.
    3. Each object is measured on its full-resolution points: its top is the 98th percentile of their
       height, its axis the centre of the circle fitted to its outer wall (`SegmentConfig.wall_fraction`;
       the centroid of the hull of its top band when the wall shows too few points), its radius that
       of the disc with the area of its footprint (the unseen cells the map filled included).

    A camera with noise (`SegmentConfig.noise_1m_m`; ``frames``: how many frames ``depth`` is the
    median of) first has its depth median-filtered and its flying pixels dropped (`clean_depth`),
    and every height threshold is at least `SegmentConfig.noise_sigmas` of its RMS. A hole (0 m, no
    depth) is never read as geometry: the map fills it from its seen neighbours.
    """
    from scipy import ndimage

    cfg = config or SegmentConfig()
    h, w = depth.shape
    valid = np.isfinite(depth) & (depth > 0) & (depth < 10.0)
    if not valid.any():
        return SceneObjects()
    raise_m, band_m = cfg.raise_m, cfg.top_band_m
    if cfg.noisy:
        z_m = float(np.median(depth[valid]))
        depth = clean_depth(depth, cfg.sigma_at(z_m, frames), cfg)
        valid = depth > 0
        raise_m, band_m = cfg.step_m(cfg.raise_m, z_m, frames), cfg.step_m(cfg.top_band_m, z_m, frames)
        # a face seen edge-on (the plate's front) spreads along the camera's rays by the noise: a strip
        # that wide is no part
        cfg = replace(
            cfg,
            raise_m=raise_m,
            top_band_m=band_m,
            circle_residual_m=cfg.step_m(cfg.circle_residual_m, z_m, frames),
            min_width_m=cfg.step_m(cfg.min_width_m, z_m, frames),
        )
    # about one pixel per map cell: the pixel footprint at the median depth sets the stride, and the
    # cell size when the image is too coarse for the configured cells (a sparse map splits objects)
    footprint_m = float(np.median(depth[valid])) / camera.focal_px
    stride = max(1, int(cfg.cell_m / footprint_m))
    if footprint_m > cfg.cell_m:
        cfg = replace(cfg, cell_m=min(footprint_m * 1.05, cfg.max_cell_m))
    uv, pts = _back_project(depth, camera, cfg, (slice(0, h, stride), slice(0, w, stride)))
    out = SceneObjects()
    if len(pts) == 0:
        return out
    pad = round(cfg.floor_m / cfg.cell_m)
    origin = pts[:, :2].min(axis=0) - pad * cfg.cell_m
    ij = np.floor((pts[:, :2] - origin) / cfg.cell_m).astype(int)  # (N, 2) height-map cells
    shape = tuple(ij.max(axis=0) + 1 + pad)
    height = np.full(shape, -np.inf)
    order = np.argsort(pts[:, 2])  # written lowest first: each cell keeps its highest point
    height[ij[order, 0], ij[order, 1]] = pts[order, 2]  # the top surface per cell
    seen = np.isfinite(height)
    filled = _fill_from_nearest(height, seen)
    k = max(3, round(cfg.floor_m / cfg.cell_m))
    floor = ndimage.grey_opening(filled, size=(k, k))  # the table or plate under the parts
    up = filled - floor > cfg.raise_m  # seen or filled from a seen neighbour
    ground_map = floor  # what a part's height is measured from
    if cfg.noisy:  # the opening follows the noise's lows: heights are read from it lifted by the
        # median of what it left out on the floor's own cells (not near a part). The footprints keep
        # the opening itself: lifted, it would cut a gear's 10 mm disc off a one-frame map.
        flat = seen & ~ndimage.binary_dilation(up, iterations=3)
        if flat.any():
            ground_map = floor + float(np.median((filled - floor)[flat]))
    raised = seen & up
    joined = ndimage.binary_closing(raised, structure=np.ones((3, 3))) | raised
    labels, _ = ndimage.label(joined, structure=np.ones((3, 3)))
    cell_label = np.where(raised, labels, 0)
    point_label = cell_label[ij[:, 0], ij[:, 1]]  # (N,)
    for obj, box in enumerate(ndimage.find_objects(labels), 1):
        region = labels[box] == obj
        if region.sum() * cfg.cell_m**2 < cfg.min_area_m2:
            continue
        width = 2 * ndimage.distance_transform_edt(np.pad(region, 1)).max() * cfg.cell_m
        mine = point_label == obj
        if width < cfg.min_width_m or not mine.any():
            continue
        if cfg.noisy and _a_ledge(filled, ground_map, labels, box, obj, max(raise_m, cfg.lowest_part_m / 2)):
            continue
        # the full-resolution pixels of the object's image box that fall in its cells
        lo = np.maximum(uv[mine].min(axis=0) - stride, 0).astype(int)
        hi = np.minimum(uv[mine].max(axis=0) + stride + 1, (w, h)).astype(int)
        buv, bpts = _back_project(depth, camera, cfg, (slice(lo[1], hi[1]), slice(lo[0], hi[0])))
        bij = np.floor((bpts[:, :2] - origin) / cfg.cell_m).astype(int)
        inside = (bij >= 0).all(axis=1) & (bij < shape).all(axis=1)
        bij = np.clip(bij, 0, np.array(shape) - 1)
        sel = inside & (cell_label[bij[:, 0], bij[:, 1]] == obj)
        sel &= bpts[:, 2] - ground_map[bij[:, 0], bij[:, 1]] > cfg.raise_m
        if sel.sum() < 3:
            continue
        xyz = bpts[sel]
        ground = float(np.median(ground_map[box][region]))
        out.pixels.append(buv[sel])
        out.points.append(_axis_top(xyz, ground, cfg))
        out.radii.append(_footprint_radius(labels, up, box, obj, cfg.cell_m))
        out.floors.append(ground)
        out.clouds.append(xyz)
        out.spans.append(_span(xyz, camera.position))
    return out


def _span(xyz: np.ndarray, eye: np.ndarray) -> float:
    """Half the (K, 3) points' horizontal width across the line of sight from ``eye``, metres."""
    sight = xyz[:, :2].mean(axis=0) - eye[:2]
    norm = float(np.linalg.norm(sight))
    if norm < 1e-9:  # seen from straight above: the narrower of x and y
        return float(min(np.ptp(xyz[:, 0]), np.ptp(xyz[:, 1])) / 2)
    across = xyz[:, :2] @ np.array([-sight[1], sight[0]]) / norm
    lo, hi = np.percentile(across, [2.5, 97.5])
    return float(hi - lo) / 2


def _a_ledge(
    filled: np.ndarray,
    floor: np.ndarray,
    labels: np.ndarray,
    box: tuple[slice, slice],
    obj: int,
    rise_m: float,
) -> bool:
    """Object ``obj`` is the edge of a raised floor (the plate's front), not a part standing on a floor.

    The noise spreads the plate's front face towards the camera into a strip above the table in
    front of it; behind the strip, the floor is the plate, nearly as high as the strip's top. A
    part's floor is below its top all around it, even beside a taller part (which the floor's
    opening removes): the strip is a ledge when its top (the 98th percentile of its heights) rises
    less than ``rise_m`` (half the lowest part's height) above the upper quartile of the floor
    around it.
    """
    from scipy import ndimage

    grow = 3
    area = (
        slice(max(0, box[0].start - grow), box[0].stop + grow),
        slice(max(0, box[1].start - grow), box[1].stop + grow),
    )
    mine = labels[area] == obj
    ring = ndimage.binary_dilation(mine, iterations=grow) & (labels[area] == 0)
    if not ring.any():
        return False
    return bool(np.percentile(filled[area][mine], 98) - np.percentile(floor[area][ring], 75) < rise_m)


def clean_depth(depth: np.ndarray, sigma_m: float, config: SegmentConfig) -> np.ndarray:
    """A noisy depth image smoothed: its median filter, without flying pixels; holes stay 0.

    Args:
        depth: (H, W) metres, 0 (or not finite) where the camera gave none.
        sigma_m: the depth's RMS noise.
        config: the filter's size and how many RMS a flying pixel is off its neighbours' median.
    """
    valid = np.isfinite(depth) & (depth > 0)
    if not valid.any():
        return np.zeros_like(depth)
    filled = _fill_from_nearest(depth, valid)  # for the filter only: the holes stay holes
    median = _median_filter(filled, config.median_px)
    flying = np.abs(filled - median) > config.noise_sigmas * sigma_m
    return np.where(valid & ~flying, median, 0.0).astype(depth.dtype)


def _fill_from_nearest(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``values`` where ``known``, elsewhere the value of the nearest known element."""
    from scipy import ndimage

    nearest = ndimage.distance_transform_edt(~known, return_distances=False, return_indices=True)
    return values[tuple(nearest)]


def _median_filter(image: np.ndarray, size: int) -> np.ndarray:
    """The ``size`` x ``size`` median of each pixel of ``image`` (edges: the nearest pixel repeated).

    `np.partition` over the windows: three times faster than `scipy.ndimage.median_filter` here.
    """
    half = size // 2
    windows = np.lib.stride_tricks.sliding_window_view(np.pad(image, half, mode="edge"), (size, size))
    flat = windows.reshape(*image.shape, size * size)
    middle = size * size // 2
    return np.partition(flat, middle, axis=-1)[..., middle]


def _footprint_radius(
    labels: np.ndarray, up: np.ndarray, box: tuple[slice, slice], obj: int, cell_m: float
) -> float:
    """The radius of the disc with the area of object ``obj``'s footprint, metres.

    The footprint counts the raised cells nobody saw (behind its hub, in its shadow) that are nearer
    this object than any other, within 5 cells.
    """
    from scipy import ndimage

    grow = 5
    area = (
        slice(max(0, box[0].start - grow), box[0].stop + grow),
        slice(max(0, box[1].start - grow), box[1].stop + grow),
    )
    local = labels[area]
    distance, nearest = ndimage.distance_transform_edt(local == 0, return_indices=True)
    mine = (local[tuple(nearest)] == obj) & up[area] & (distance <= grow)
    return float(np.sqrt(mine.sum() / np.pi)) * cell_m


_RAYS: dict[tuple, np.ndarray] = {}
"""Camera -> (H, W, 3) world-frame ray of each pixel per metre of planar depth (computed once)."""


def _rays(camera: CameraModel) -> np.ndarray:
    key = (
        camera.width,
        camera.height,
        camera.fovy_deg,
        camera.focal_xy,
        camera.principal_point,
        camera.distortion,
        camera.position.tobytes(),
        camera.rotation.tobytes(),
    )
    rays = _RAYS.get(key)
    if rays is None:
        if len(_RAYS) > 16:
            _RAYS.clear()
        vv, uu = np.mgrid[: camera.height, : camera.width]
        uv = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float64)
        rays = (camera.pixel_to_world(uv, 1.0) - camera.position).reshape(camera.height, camera.width, 3)
        _RAYS[key] = rays
    return rays


_RECENT: list[tuple[weakref.ref, tuple, SceneObjects]] = []
"""The last few (depth image, settings, its objects): the loop finds one current image's objects once,
for the identity check, the locate and the judge."""


def objects_of(
    depth: np.ndarray, camera: CameraModel, config: SegmentConfig | None = None, frames: int = 1
) -> SceneObjects:
    """`find_objects`, remembered for the same depth array (the same object, not an equal copy)."""
    cfg = config or SegmentConfig()
    key = (cfg, frames, camera.width, camera.height, camera.position.tobytes(), camera.rotation.tobytes())
    for ref, k, objects in _RECENT:
        if ref() is depth and k == key:
            return objects
    objects = find_objects(depth, camera, cfg, frames)
    _RECENT.insert(0, (weakref.ref(depth), key, objects))
    del _RECENT[4:]
    return objects


def _back_project(
    depth: np.ndarray, camera: CameraModel, cfg: SegmentConfig, window: tuple[slice, slice]
) -> tuple[np.ndarray, np.ndarray]:
    """The valid pixels of ``depth[window]`` (strided) and their world points, below the height cap."""
    rows, cols = window
    vv, uu = np.mgrid[rows, cols]
    d = depth[rows, cols].ravel()
    ok = np.isfinite(d) & (d > 0) & (d < 10.0)
    uv = np.stack([uu.ravel()[ok], vv.ravel()[ok]], axis=1).astype(np.float64)  # (N, 2)
    # planar depth scales the pixel's ray (the point at unit depth): world = centre + d * ray
    pts = camera.position + d[ok, None] * _rays(camera)[rows, cols].reshape(-1, 3)[ok]  # (N, 3)
    x0, y0, x1, y1 = cfg.area_m
    near = (pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 1] > y0) & (pts[:, 1] < y1)
    near &= (pts[:, 2] > cfg.min_height_m) & (pts[:, 2] <= cfg.max_height_m)
    return uv[near], pts[near]


def _axis_top(xyz: np.ndarray, ground: float, cfg: SegmentConfig) -> np.ndarray:
    """(3,) an object's axis at its top, from its (K, 3) points (see `find_objects`)."""
    from scipy.spatial import ConvexHull, QhullError

    z = xyz[:, 2]
    top = float(np.percentile(z, 98))
    band = xyz[z >= top - cfg.top_band_m, :2]  # (B, 2)

    rough = (band.min(axis=0) + band.max(axis=0)) / 2  # the top's box centre: which wall is the outer one
    wall = xyz[(z > top - cfg.wall_fraction * (top - ground)) & (z < top - cfg.top_band_m), :2]
    reach = np.linalg.norm(band - rough, axis=1).max()
    wall = wall[np.linalg.norm(wall - rough, axis=1) >= 0.75 * reach]  # the outer wall, not a bore's
    centre = _fit_circle(wall, cfg.circle_residual_m, cfg.circle_radius_m)
    if centre is None or np.linalg.norm(centre - rough) > cfg.centre_jump_m:
        try:
            hull = ConvexHull(band)
            centre = _polygon_centroid(band[hull.vertices])
        except (QhullError, ValueError):  # a band of one row or column of points
            centre = band.mean(axis=0)
    return np.array([centre[0], centre[1], top])


def _fit_circle(xy: np.ndarray, max_residual_m: float, radius_m: tuple[float, float]) -> np.ndarray | None:
    """The centre of the circle through (K, 2) points (algebraic least squares); None if not one.

    Not one: fewer than 6 points, a radius outside ``radius_m``, or a median residual over
    ``max_residual_m``.
    """
    if len(xy) < 6:
        return None
    a = np.stack([xy[:, 0], xy[:, 1], np.ones(len(xy))], axis=1)  # x^2 + y^2 = 2cx x + 2cy y + c
    sol, *_ = np.linalg.lstsq(a, (xy**2).sum(axis=1), rcond=None)
    centre = sol[:2] / 2
    r2 = sol[2] + (centre**2).sum()
    if r2 <= 0:
        return None
    radius = float(np.sqrt(r2))
    residual = np.abs(np.linalg.norm(xy - centre, axis=1) - radius)
    if not radius_m[0] < radius < radius_m[1] or np.median(residual) > max_residual_m:
        return None
    return centre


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


def snap_to_fixture(point: np.ndarray, cell: Cell | None, config: SegmentConfig) -> np.ndarray:
    """``point`` (a copy), put on the axis of the cell's fixture it stands at, if any.

    What stands at a shaft is on its axis (`SegmentConfig.snap_to_fixtures`, within
    `SegmentConfig.fixture_radius_m`).
    """
    point = np.array(point, float)
    if cell is not None and config.snap_to_fixtures:
        shaft, off = cell.nearest_shaft((point[0], point[1]))
        if off <= config.fixture_radius_m:
            point[:2] = shaft.xy_m
    return point


def segment_locate(
    config: SegmentConfig | None = None, window_px: int = 6, cell: Cell | None = None
) -> LocateFn:
    """Locate a marker at the centre of the top of the object it stands for.

    The current image's objects are found in its depth (`find_objects`, once per scene); the markers
    of the marker's kind on the current image (all parts, or all locations) are matched to them
    jointly (`match_markers`), so a point anywhere on a part, or beside it, gives that part's
    centre, and a point that strayed towards a neighbour does not take the neighbour. A marker
    matched to no object (a free spot on the table) is located by its depth alone, like
    `depth_locate`. Only the depth image and the camera are read: what an RGB-D robot has.

    With the cell given, its work area and height cap set the map, and a location marker is matched
    only to an object standing at one of the cell's fixtures (a shaft, bare or with a part on it):
    never to a part lying on the table, so a table spot beside a gear is located on the table, not on
    the gear's hub.

    Args:
        config: the height-map settings (default: the cell's, else `SegmentConfig()`).
        window_px: half-size of the window the fall-back depth is read in.
        cell: the cell's geometry, or None.
    """
    if config is None:
        config = SegmentConfig.for_cell(cell) if cell is not None else SegmentConfig()
    cfg = config
    fallback = depth_locate(window_px)
    cache: weakref.WeakKeyDictionary[MarkedScene, tuple[SceneObjects, dict[str, dict[int, int]]]]
    cache = weakref.WeakKeyDictionary()  # per scene, found once

    def fixtures_only(objects: SceneObjects) -> tuple[SceneObjects, list[int]]:
        """The objects standing at a fixture, and their indices in ``objects``."""
        if cell is None:
            return objects, list(range(len(objects.points)))
        keep = [
            i
            for i, p in enumerate(objects.points)
            if cell.nearest_shaft((p[0], p[1]))[1] <= cfg.fixture_radius_m
        ]
        return SceneObjects([objects.pixels[i] for i in keep], [objects.points[i] for i in keep]), keep

    def locate(marker: Marker, scene: MarkedScene) -> np.ndarray:
        images = _source(scene)
        assert images.depth is not None and images.camera is not None
        key = scene
        if key not in cache:
            objects = objects_of(images.depth, images.camera, cfg, images.depth_frames)
            max_px = cfg.snap_px * images.depth.shape[1] / 512
            current = scene.in_image("current")
            parts = [m for m in current if m.kind == "object"]
            places = [
                m for m in current if m.kind == "location" and (cell is None or m.label not in cell.spots)
            ]
            at_fixtures, index = fixtures_only(objects)
            matches = {
                "object": match_markers(parts, objects, max_px),
                "location": {m: index[o] for m, o in match_markers(places, at_fixtures, max_px).items()},
            }
            cache[key] = (objects, matches)
        objects, matches = cache[key]
        index = matches[marker.kind].get(marker.id)
        if index is None:
            return fallback(marker, scene)
        return snap_to_fixture(objects.points[index], cell, cfg)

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
