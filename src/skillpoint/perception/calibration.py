"""Is the camera where the cell file says? The fixtures, seen in depth, against the cell's geometry.

A hand-eye calibration is good to a few millimetres and a few tenths of a degree; at 0.7 m, 0.3 deg
moves every back-projected point by 3.7 mm, which a learned insert does not forgive. The cell file
says where the table is (``table_z_m``) and where each shaft stands (``shafts``), so a depth image
of the cell holds what it takes to see the error and take it out:

1. **the table plane**: the depth points near the table's height (the largest flat surface within
   `RegistrationConfig.search_m` of it) are fitted with a plane, robustly (its inliers refitted
   twice); turning that plane flat and onto ``table_z_m`` fixes the camera's tilt and height;
2. **the fixtures**: each shaft's object in the depth map (`skillpoint.perception.locate`), bare or
   with a part on it, is matched to the nearest shaft of the cell within the search radius; the
   median shift of the seen axes onto the cell's fixes the camera's remaining x and y (and, with
   `RegistrationConfig.fit_yaw`, a 2-D rigid fit its yaw).

The two make one rigid correction of the world frame the camera model reports (`CameraCorrection`);
`CameraCorrection.apply` moves the camera model by it, so every later back-projection lands in the
cell file's frame. `skillpoint cell check` reports the offsets and refuses a cell whose fixtures
disagree with each other after the correction by more than the skills can absorb. The loop registers
the camera once per episode, on its first parked capture (`skillpoint.agent.AgentConfig.register_camera`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from skillpoint.cell import Cell
from skillpoint.geometry import CameraModel
from skillpoint.perception.locate import SegmentConfig, find_objects


@dataclass(frozen=True)
class RegistrationConfig:
    """How the camera is registered against the cell.

    Attributes:
        search_m: how far (each way, metres) the table and each fixture are looked for from where the
            cell file puts them: the largest calibration error the registration can see.
        plate_margin: with a base plate above the table, the table is looked for within this share of
            the plate's height (so the plate's top is never taken for it).
        inlier_sigmas: a point is on the table plane within this many depth RMS (plus ``floor_m``).
        floor_m: the plane's inlier band on an exact camera, metres.
        stride_px: every this many pixels are used for the plane.
        bin_m: the height histogram's bin, metres: the table is first found as its fullest bin.
        apply_above_m: a correction that moves no fixture and no table point by more than this is not
            applied (the camera and the cell file agree; an exact camera's registration is left alone).
        apply_above_px: nor one below this many pixel footprints at the table: a fixture's axis is
            seen to about a pixel, so a smaller offset is the image's resolution, not the camera's pose.
        max_residual_m: a fixture still this far from the cell file's after the correction means the
            cell file and the cell disagree (a shaft moved), not the camera: `cell check` refuses it.
            A d435's depth sees a 9 mm shaft's axis to 1-2 mm, and an insert from 4 mm off leaves the
            gear on the tip (benchmarks/locate_accuracy.py), so 3 mm.
        fit_yaw: also fit a turn about the vertical to the fixtures. Off by default: a camera turned
            by a few tenths of a degree about its own centre moves the table mostly sideways, while a
            yaw fitted to three shafts in a row 0.1 m apart, each seen to about 1 mm, is uncertain by
            about half a degree, which moves a part 0.15 m from them by more than it corrects.
    """

    search_m: float = 0.015
    plate_margin: float = 0.6
    inlier_sigmas: float = 3.0
    floor_m: float = 0.001
    stride_px: int = 2
    bin_m: float = 0.001
    apply_above_m: float = 0.0005
    apply_above_px: float = 1.0
    max_residual_m: float = 0.003
    fit_yaw: bool = False


@dataclass(frozen=True)
class CameraCorrection:
    """A rigid correction of the camera's world frame: x_cell = rotation @ x_reported + translation.

    Attributes:
        rotation: (3, 3).
        translation: (3,) metres.
        before: shaft label -> (dx, dy) of its seen axis from the cell file's, metres, before the
            correction.
        after: the same after it (the residual).
        tilt_deg: the table plane's tilt as first seen, degrees.
        table_offset_m: the table's height as first seen minus the cell file's, metres.
        applied: whether it moves the camera (False: too small to matter, or not found).
        note: what was found, in words (a fixture not seen, no table plane).
    """

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    before: dict[str, tuple[float, float]] = field(default_factory=dict)
    after: dict[str, tuple[float, float]] = field(default_factory=dict)
    tilt_deg: float = 0.0
    table_offset_m: float = 0.0
    applied: bool = False
    note: str = ""

    def apply(self, camera: CameraModel) -> CameraModel:
        """The camera model moved into the cell file's frame (unchanged when not applied)."""
        if not self.applied:
            return camera
        return replace(
            camera,
            position=self.rotation @ camera.position + self.translation,
            rotation=self.rotation @ camera.rotation,
        )

    @property
    def max_offset_m(self) -> float:
        """The largest fixture offset before the correction, metres."""
        return max((math.hypot(*d) for d in self.before.values()), default=0.0)

    @property
    def max_residual_m(self) -> float:
        """The largest fixture offset after it, metres."""
        return max((math.hypot(*d) for d in self.after.values()), default=0.0)

    @property
    def yaw_deg(self) -> float:
        """The correction's turn about the vertical, degrees."""
        return math.degrees(math.atan2(self.rotation[1, 0], self.rotation[0, 0]))

    def describe(self) -> str:
        """One line: what the camera's error was and what was done about it."""
        if not self.before:
            return f"camera not registered: {self.note}"
        t = self.translation * 1000
        what = "corrected" if self.applied else "left as it is (within the dead band)"
        return (
            f"camera {what}: fixtures {self.max_offset_m * 1000:.1f} mm off before, "
            f"{self.max_residual_m * 1000:.1f} mm after; table tilted {self.tilt_deg:.2f} deg, "
            f"{self.table_offset_m * 1000:+.1f} mm; shift ({t[0]:+.1f}, {t[1]:+.1f}, {t[2]:+.1f}) mm, "
            f"yaw {self.yaw_deg:+.2f} deg" + (f"; {self.note}" if self.note else "")
        )

    def to_dict(self) -> dict:
        """JSON-ready form (the trace, `cell check --json`)."""
        return {
            "applied": self.applied,
            "rotation": self.rotation.tolist(),
            "translation_m": self.translation.tolist(),
            "fixture_offset_before_m": {k: list(v) for k, v in self.before.items()},
            "fixture_offset_after_m": {k: list(v) for k, v in self.after.items()},
            "max_offset_mm": round(self.max_offset_m * 1000, 2),
            "max_residual_mm": round(self.max_residual_m * 1000, 2),
            "tilt_deg": round(self.tilt_deg, 3),
            "table_offset_mm": round(self.table_offset_m * 1000, 2),
            "yaw_deg": round(self.yaw_deg, 3),
            "note": self.note,
        }


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    v, c = np.cross(a, b), float(np.dot(a, b))
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def _table_plane(
    depth: np.ndarray,
    camera: CameraModel,
    cell: Cell,
    seg: SegmentConfig,
    frames: int,
    cfg: RegistrationConfig,
) -> tuple[np.ndarray, np.ndarray] | None:
    """(unit normal pointing up, a point on it) of the table as the camera reports it, or None."""
    rows = slice(0, depth.shape[0], cfg.stride_px)
    cols = slice(0, depth.shape[1], cfg.stride_px)
    d = depth[rows, cols]
    vv, uu = np.mgrid[rows, cols]
    ok = np.isfinite(d) & (d > 0)
    if ok.sum() < 50:
        return None
    uv = np.stack([uu[ok], vv[ok]], axis=1).astype(np.float64)
    pts = camera.pixel_to_world(uv, d[ok].astype(np.float64))
    x0, y0, x1, y1 = cell.work_area_m
    pts = pts[(pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 1] > y0) & (pts[:, 1] < y1)]
    plate = cell.base_z_m - cell.table_z_m
    reach = min(cfg.search_m, cfg.plate_margin * plate) if plate > 0 else cfg.search_m
    near = pts[np.abs(pts[:, 2] - cell.table_z_m) < reach]
    if len(near) < 50:
        return None
    z_m = float(np.median(d[ok]))
    band = cfg.floor_m + cfg.inlier_sigmas * seg.sigma_at(z_m, frames)
    # the table's height: the fullest bin, then a plane through the points near it, refitted
    hist, edges = np.histogram(near[:, 2], bins=max(4, round(2 * reach / cfg.bin_m)))
    mode = float(edges[np.argmax(hist)] + (edges[1] - edges[0]) / 2)
    inliers = near[np.abs(near[:, 2] - mode) < max(band, 2 * reach / len(hist))]
    for _ in range(3):
        if len(inliers) < 50:
            return None
        a = np.c_[inliers[:, 0], inliers[:, 1], np.ones(len(inliers))]
        (gx, gy, c), *_ = np.linalg.lstsq(a, inliers[:, 2], rcond=None)
        residual = near[:, 2] - (gx * near[:, 0] + gy * near[:, 1] + c)
        inliers = near[np.abs(residual) < band]
    normal = np.array([-gx, -gy, 1.0])
    normal /= np.linalg.norm(normal)
    centre = inliers.mean(axis=0)
    centre[2] = gx * centre[0] + gy * centre[1] + c
    return normal, centre


def _kabsch_2d(seen: np.ndarray, want: np.ndarray) -> tuple[float, np.ndarray]:
    """(yaw, (2,) translation) taking (K, 2) ``seen`` onto ``want`` (K >= 2: rotation too)."""
    if len(seen) < 2:
        return 0.0, (want - seen).mean(axis=0)
    ps, pw = seen.mean(axis=0), want.mean(axis=0)
    a, b = seen - ps, want - pw
    yaw = math.atan2(float((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum()), float((a * b).sum()))
    r = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    return yaw, pw - r @ ps


def _fixtures(
    depth: np.ndarray, camera: CameraModel, cell: Cell, seg: SegmentConfig, frames: int, reach: float
) -> dict[str, np.ndarray]:
    """Shaft label -> (2,) the seen axis of the object standing nearest it within ``reach``."""
    objects = find_objects(depth, camera, seg, frames)
    seen: dict[str, np.ndarray] = {}
    for label, shaft in cell.shafts.items():
        best, where = reach, None
        for p in objects.points:
            off = math.dist(p[:2], shaft.xy_m)
            if off < best and p[2] > cell.base_z_m:
                best, where = off, np.asarray(p[:2], float)
        if where is not None:
            seen[label] = where
    return seen


def register_camera(
    depth: np.ndarray,
    camera: CameraModel,
    cell: Cell,
    frames: int = 1,
    config: RegistrationConfig | None = None,
) -> CameraCorrection:
    """The correction that puts the table and the fixtures the depth shows where the cell file does.

    Args:
        depth: (H, W) metric depth of the scene camera, the arm parked out of view.
        camera: the camera model as reported (or as the cell file gives it).
        cell: the cell's table height and shafts.
        frames: how many frames ``depth`` is fused from.
        config: search range and tolerances.
    """
    cfg = config or RegistrationConfig()
    seg = SegmentConfig.for_cell(cell)
    plane = _table_plane(depth, camera, cell, seg, frames, cfg)
    if plane is None:
        return CameraCorrection(note="no table plane within the search range of the cell file's table height")
    normal, centre = plane
    tilt = _rotation_between(normal, np.array([0.0, 0.0, 1.0]))
    # turn about the plane's centre, then lift it onto the table: x1 = tilt (x - c) + c + dz
    lift = np.array([0.0, 0.0, cell.table_z_m - centre[2]])
    r1, t1 = tilt, centre - tilt @ centre + lift
    levelled = CameraCorrection(rotation=r1, translation=t1, applied=True).apply(camera)
    reach = cfg.search_m
    seen0 = _fixtures(depth, camera, cell, seg, frames, reach)
    seen = _fixtures(depth, levelled, cell, seg, frames, reach)
    tilt_deg = math.degrees(math.acos(min(1.0, float(normal[2]))))
    offset = float(centre[2] - cell.table_z_m)
    if not seen:
        return CameraCorrection(
            tilt_deg=tilt_deg,
            table_offset_m=offset,
            note=f"no fixture seen within {reach * 1000:.0f} mm of where the cell file puts one",
        )
    labels = sorted(seen)
    want = np.array([cell.shafts[k].xy_m for k in labels])
    seen_xy = np.array([seen[k] for k in labels])
    if cfg.fit_yaw:
        yaw, t_xy = _kabsch_2d(seen_xy, want)
    else:  # the median shift: a fixture seen badly does not pull the others
        yaw, t_xy = 0.0, np.median(want - seen_xy, axis=0)
    r2 = np.eye(3)
    r2[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    t2 = np.array([t_xy[0], t_xy[1], 0.0])
    rotation, translation = r2 @ r1, r2 @ t1 + t2
    before = {k: tuple(float(v) for v in seen0[k] - cell.shafts[k].xy_m) for k in sorted(seen0)}
    after = {k: tuple(float(v) for v in (r2[:2, :2] @ seen[k] + t_xy) - cell.shafts[k].xy_m) for k in labels}
    missing = sorted(set(cell.shafts) - set(seen))
    # how far the correction moves a table point under the camera: at the table's centre
    moved = float(np.linalg.norm(rotation @ centre + translation - centre))
    footprint = float(np.median(depth[np.isfinite(depth) & (depth > 0)])) / camera.focal_px
    dead_band = max(cfg.apply_above_m, cfg.apply_above_px * footprint)
    applied = max(moved, max((math.hypot(*d) for d in before.values()), default=0.0)) > dead_band
    return CameraCorrection(
        rotation=rotation,
        translation=translation,
        before=before,
        after=after,
        tilt_deg=tilt_deg,
        table_offset_m=offset,
        applied=applied,
        note=f"not seen: {', '.join(missing)}" if missing else "",
    )
