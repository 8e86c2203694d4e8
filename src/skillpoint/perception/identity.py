"""The identity check: does the thing a Stage-1 point lands on match the name it was asked for?

A real pointer sometimes names the wrong part: the "small gear" point lands on the medium gear, the
"middle shaft" point on the left shaft. The loop must not act on such a label blindly. Before the
points are marked (so the reasoner, model or rule, sees consistent markers), every point on an
image with depth (the current image, and the goal image when its depth was captured) is matched to
the objects of that depth map (`skillpoint.perception.cellview`) and checked against the cell:

- a **part** point must land on an object of that part's size (radius and height against the part
  table). If it lands on another part's object and exactly one object of the named part's size is
  seen, the point is **moved** there (the geometry's answer); if none is seen, the point is
  **dropped** (the name is missing this time; the loop points again next iteration). A point on an
  object no part fits, or on nothing (a part in the gripper), is kept: there is nothing to check it
  against;
- a **shaft** point must land on the object standing at that shaft (the cell's fixture position); a
  point on another shaft, or on a part on the table, is moved to the named shaft;
- a **table spot** point must be within `IdentityConfig.spot_radius_m` of the spot's marking (the
  cell's spot position); otherwise it is moved onto it.

Every correction is an `IdentityCheck` in the trace, with the pixel before and after and the reason.
The object image (no depth) is not checked.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from skillpoint.cell import Cell
from skillpoint.geometry import CameraModel
from skillpoint.perception.cellview import CellView
from skillpoint.perception.locate import match_markers
from skillpoint.types import ImageName, Marker, Point, PointingResult


@dataclass(frozen=True)
class IdentityConfig:
    """How points are matched to objects.

    Attributes:
        snap_px: a point farther than this from every object (pixels at 512 px wide, scaled) is on
            nothing.
        spot_radius_m: a table-spot point must land within this of the spot's marking.
    """

    snap_px: float = 40.0
    spot_radius_m: float = 0.025


@dataclass(frozen=True)
class IdentityCheck:
    """One point the identity check changed (written to the trace).

    Attributes:
        image: the image.
        label: the name the point was asked for.
        action: ``moved`` or ``dropped``.
        reason: why, in words (what it landed on, what the geometry says).
        uv: the point's pixel as Stage 1 gave it.
        new_uv: where it was moved, or None when dropped.
    """

    image: str
    label: str
    action: str
    reason: str
    uv: tuple[float, float]
    new_uv: tuple[float, float] | None

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "image": self.image,
            "label": self.label,
            "action": self.action,
            "reason": self.reason,
            "uv": list(self.uv),
            "new_uv": None if self.new_uv is None else list(self.new_uv),
        }


def check_identity(
    pointing: PointingResult,
    views: Mapping[ImageName, CellView],
    camera: CameraModel,
    cell: Cell,
    config: IdentityConfig | None = None,
) -> tuple[PointingResult, tuple[IdentityCheck, ...]]:
    """Check every point of ``pointing`` on an image that has a view (see the module docstring).

    Args:
        pointing: Stage 1's result.
        views: image name -> what its depth shows (``current``, and ``goal`` when it has depth).
        camera: the camera of those images (the goal image is taken by the same camera).
        cell: the cell's parts, shafts and spots.
        config: matching settings.

    Returns:
        The checked points (moved ones moved, dropped ones recorded as missing) and the checks.
    """
    cfg = config or IdentityConfig()
    points = list(pointing.points)
    missing = list(pointing.missing)
    checks: list[IdentityCheck] = []
    for image, view in views.items():
        mine = [i for i, p in enumerate(points) if p is not None and p.image == image]  # not dropped
        max_px = cfg.snap_px * camera.width / 512
        parts = [i for i in mine if points[i].label in cell.parts]
        places = [i for i in mine if points[i].label in cell.shafts or points[i].label in cell.spots]
        for i, new in _check_parts(points, parts, view, camera, max_px).items():
            checks.append(new[1])
            points[i] = new[0]
        for i, new in _check_places(points, places, view, camera, cell, cfg, max_px).items():
            checks.append(new[1])
            points[i] = new[0]
    kept = tuple(p for p in points if p is not None)
    for c in checks:
        if c.action == "dropped":
            missing.append((c.image, c.label))
    return (
        PointingResult(kept, tuple(missing), pointing.calls, pointing.perturbed),
        tuple(checks),
    )


def _moved(p: Point, uv: tuple[float, float], reason: str) -> tuple[Point, IdentityCheck]:
    return Point(p.image, p.label, *uv), IdentityCheck(p.image, p.label, "moved", reason, (p.u, p.v), uv)


def _pixel(camera: CameraModel, world: np.ndarray) -> tuple[float, float]:
    uv, _ = camera.world_to_pixel(np.asarray(world, float))
    return float(uv[0, 0]), float(uv[0, 1])


def _markers(points: list, indices: list[int], kind: str) -> list[Marker]:
    return [Marker(i, points[i].image, points[i].label, points[i].u, points[i].v, kind) for i in indices]


def _check_parts(
    points: list, indices: list[int], view: CellView, camera: CameraModel, max_px: float
) -> dict[int, tuple[Point | None, IdentityCheck]]:
    """Part points: the object under each (jointly matched) must be of the named part's size."""
    out: dict[int, tuple[Point | None, IdentityCheck]] = {}
    matched = match_markers(_markers(points, indices, "object"), view.objects, max_px)
    for i in indices:
        p = points[i]
        obj = matched.get(i)
        if obj is None:
            continue  # on nothing the map holds (a part in the gripper): nothing to check against
        here = [s for s in view if s.index == obj and s.part is not None]
        if not here or any(s.part == p.label for s in here):
            continue  # an unknown object, or the named part (or a part hidden under it)
        what = " and ".join(f"the {s.part}" for s in here)
        named = [s for s in view.of(p.label) if not s.hidden]
        if len(named) == 1:
            uv = _pixel(camera, view.objects.points[named[0].index])
            reason = f"it lands on {what}; the {p.label}'s size is seen at {named[0].describe()}"
            out[i] = _moved(p, uv, reason)
        else:
            seen = "no object" if not named else f"{len(named)} objects"
            reason = f"it lands on {what}, and {seen} of the {p.label}'s size is seen: pointing again"
            out[i] = (None, IdentityCheck(p.image, p.label, "dropped", reason, (p.u, p.v), None))
    return out


def _check_places(
    points: list,
    indices: list[int],
    view: CellView,
    camera: CameraModel,
    cell: Cell,
    cfg: IdentityConfig,
    max_px: float,
) -> dict[int, tuple[Point | None, IdentityCheck]]:
    """Shaft and spot points: each must be at the fixture or marking it names."""
    out: dict[int, tuple[Point | None, IdentityCheck]] = {}
    shafts = [i for i in indices if points[i].label in cell.shafts]
    matched = match_markers(_markers(points, shafts, "location"), view.objects, max_px)
    for i in shafts:
        p = points[i]
        obj = matched.get(i)
        here = [s for s in view if s.index == obj] if obj is not None else []
        at = next((s.shaft for s in here if s.shaft is not None), None)
        if obj is None or at == p.label:
            continue  # on nothing (the depth locate decides), or on the named shaft
        shaft = cell.shafts[p.label]
        mine = next((s for s in view.at(p.label) if not s.hidden), None)
        tip = view.objects.points[mine.index] if mine is not None else np.array([*shaft.xy_m, shaft.tip_z_m])
        uv = _pixel(camera, tip)
        landed = f"the {at}" if at is not None else ("; ".join(s.describe() for s in here) or "an object")
        reason = f"it lands on {landed}, not the {p.label} (the cell's fixture): moved onto it"
        out[i] = _moved(p, uv, reason)
    for i in indices:
        p = points[i]
        if p.label not in cell.spots:
            continue
        spot = np.array([*cell.spots[p.label], cell.table_z_m])
        uv = _pixel(camera, spot)
        # how far the point's ray meets the table from the marking (the table plane; no part's depth)
        ray_to = _table_point(camera, (p.u, p.v), cell.table_z_m)
        if ray_to is not None and np.linalg.norm(ray_to[:2] - spot[:2]) <= cfg.spot_radius_m:
            continue
        where = "off the table" if ray_to is None else "away from"
        reason = f"it lands {where} the {p.label}'s marking: moved onto it"
        out[i] = _moved(p, uv, reason)
    return out


def _table_point(camera: CameraModel, uv: tuple[float, float], table_z: float) -> np.ndarray | None:
    """Where a pixel's ray meets the table plane, or None when it does not (above the horizon)."""
    ray = camera.pixel_to_world(np.asarray(uv, float), 1.0)[0] - camera.position
    if abs(ray[2]) < 1e-9:
        return None
    t = (table_z - camera.position[2]) / ray[2]
    return camera.position + t * ray if t > 0 else None
