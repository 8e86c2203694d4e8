"""What a depth image shows of the cell: which part is where, and at which level.

Every object of the depth map (`skillpoint.perception.locate.find_objects`) is read against the
cell's part table and fixtures (`skillpoint.cell.Cell`), with no colour and no simulator:

- **where**: an object centred within `CellViewConfig.fixture_radius_m` of a shaft's axis stands at
  that shaft (a part cannot lie flat that close to a shaft without being on it); any other object is
  on the table;
- **which part**: the part whose outer radius is nearest the footprint's radius, within
  `Cell.radius_tolerance_m` (gears of 16/23/30 mm and a 9 mm ring are 7 mm apart or more), and, on
  the table, whose height matches the object's within `CellViewConfig.height_tolerance_m` (a 20 mm
  block is not a 24 mm gear); nothing fits: an unknown object. At a shaft a footprint no wider than
  the shaft is the bare shaft;
- **which level** (at a shaft): the part's bottom is its top minus its height, where its top is the
  highest point of its ring outside the shaft (the shaft's tip stands above a 10 mm ring). The bottom
  is read against the base the shafts stand on (``down``: seated on the base), the base plus another
  part's height (``on:<that part>``: seated on it, e.g. a gear on its spacer ring, which the gear then
  hides), or the shaft's tip (``tip``: resting on the tip, not gone down), within
  `Cell.level_tolerance_m` (half of the 10 mm steps between these); on the table: ``flat`` or
  ``unknown`` (nothing of the part table lies flat there: a distractor, a part tipped over).

What the robot holds is not in the map (points above `Cell.max_part_z_m` are left out), so a part
in the gripper is simply not seen.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from skillpoint.cell import Cell
from skillpoint.geometry import CameraModel
from skillpoint.perception.locate import SceneObjects, SegmentConfig, objects_of


@dataclass(frozen=True)
class CellViewConfig:
    """Measurement tolerances of reading a depth map against the cell.

    Attributes:
        fixture_radius_m: an object centred this close to a shaft's axis stands at that shaft.
        height_tolerance_m: a part on the table is as tall as its part table says within this (the
            depth camera's height error at the table; the simulator's is under 0.5 mm).
        shaft_clearance_m: points this far beyond the shaft's radius from its axis belong to a part
            on the shaft, not to the shaft.
        place_tolerance_m: a placed part must lie within this of the table spot it was sent to,
            horizontally (the observed judge's ``place``).
        estimate_samples: a height read from a depth with noise is a statistic of at least this many
            independent points of a surface (a top, a floor): its error is the depth's RMS over the
            square root of this; ``height_tolerance_m`` is widened to 4 such errors (of two
            readings) when that is larger.
    """

    fixture_radius_m: float = 0.012
    height_tolerance_m: float = 0.0025
    shaft_clearance_m: float = 0.0015
    place_tolerance_m: float = 0.02
    estimate_samples: float = 16.0


@dataclass(frozen=True)
class Sighting:
    """One object of the depth map, read against the cell.

    Attributes:
        part: the part label its size fits; None for a bare shaft or an object no part fits.
        shaft: the shaft it stands at; None: on the table.
        level: at a shaft ``bare`` (nothing on it), ``down``, ``on:<label>``, ``tip`` or ``unknown``;
            on the table ``flat`` or ``unknown`` (no part of the table lies flat with its size and
            height: a distractor, a part tipped over).
        xy: its axis, world x and y, metres.
        top_z: its highest point, metres.
        bottom_z: its part's bottom face (top minus the part's height), or None.
        radius_m: its footprint's radius, metres.
        index: the object's index in the `SceneObjects` it was read from.
        hidden: a part inferred under another one (``on:<label>``), not seen itself.
    """

    part: str | None
    shaft: str | None
    level: str
    xy: tuple[float, float]
    top_z: float
    bottom_z: float | None
    radius_m: float
    index: int
    hidden: bool = False

    @property
    def seated(self) -> bool:
        """Gone down its shaft: on the base, or on a part below it."""
        return (
            self.shaft is not None
            and self.part is not None
            and (self.level == "down" or self.level.startswith("on:"))
        )

    def describe(self) -> str:
        """A short phrase: ``the medium gear seated on the middle shaft``."""
        what = f"the {self.part}" if self.part else "an unknown object"
        if self.shaft is None:
            return f"{what} on the table ({self.level})"
        if self.part is None:
            return f"the {self.shaft}, bare" if self.level == "bare" else f"{what} at the {self.shaft}"
        how = {"down": "seated on", "tip": "resting on the tip of", "unknown": "at"}.get(self.level)
        if how is None:  # on:<part>
            how = f"seated on the {self.level[3:]} on"
        return f"{what} {how} the {self.shaft}"


@dataclass(frozen=True)
class CellView:
    """Everything one depth image shows of the cell.

    Attributes:
        sightings: one per object, plus the parts inferred hidden under others.
        objects: the objects they were read from (pixels, points, radii).
    """

    sightings: tuple[Sighting, ...]
    objects: SceneObjects = field(default_factory=SceneObjects)

    def __iter__(self) -> Iterator[Sighting]:
        return iter(self.sightings)

    def of(self, part: str) -> list[Sighting]:
        """Every sighting of ``part`` (none, one, or more when the map is ambiguous)."""
        return [s for s in self.sightings if s.part == part]

    def where(self, part: str) -> Sighting | None:
        """The one sighting of ``part``, or None when it is not seen (or seen more than once)."""
        found = self.of(part)
        return found[0] if len(found) == 1 else None

    def at(self, shaft: str) -> list[Sighting]:
        """What stands at ``shaft``, bottom first (a hidden part under the one seen)."""
        here = [s for s in self.sightings if s.shaft == shaft]
        return sorted(here, key=lambda s: (not s.hidden, s.top_z))

    def parts(self) -> set[str]:
        """Every part label seen (or inferred hidden)."""
        return {s.part for s in self.sightings if s.part is not None}

    def describe(self) -> str:
        """One line per sighting."""
        return "; ".join(s.describe() for s in self.sightings if s.level != "bare") or "nothing on the cell"


def view_cell(
    depth: np.ndarray,
    camera: CameraModel,
    cell: Cell,
    config: CellViewConfig | None = None,
    objects: SceneObjects | None = None,
    frames: int = 1,
) -> CellView:
    """Read a depth image against the cell (see the module docstring).

    Args:
        depth: (H, W) metric planar depth.
        camera: its camera.
        cell: the cell's geometry (its camera's stated noise widens the height tolerance).
        config: measurement tolerances.
        objects: the depth map's objects when already found (`find_objects`), else found here.
        frames: how many frames ``depth`` is fused from.
    """
    cfg = config or CellViewConfig()
    seg = segment_config(cell)
    if seg.noisy:  # a height is a top minus a floor: two readings, each with the camera's RMS
        z_m = float(camera.position[2] - cell.table_z_m)
        error = seg.sigma_at(z_m, frames) / cfg.estimate_samples**0.5  # of a median of many points
        tol = max(cfg.height_tolerance_m, seg.noise_sigmas * error * 2**0.5)
        cfg = replace(cfg, height_tolerance_m=tol)
    if objects is None:
        objects = objects_of(depth, camera, seg, frames)
    sightings: list[Sighting] = []
    for i in range(len(objects.points)):
        sightings.extend(_read(objects, i, cell, cfg, seg.noisy))
    return CellView(tuple(sightings), objects)


def segment_config(cell: Cell) -> SegmentConfig:
    """The height-map settings for this cell: its work area, height cap and camera noise."""
    return SegmentConfig.for_cell(cell)


def _fit_radius(radius: float, cell: Cell, labels: list[str] | None = None) -> list[str]:
    """Parts whose radius is within the cell's tolerance of ``radius``, nearest first."""
    tol = cell.radius_tolerance_m
    names = labels if labels is not None else list(cell.parts)
    fits = [p for p in names if abs(cell.parts[p].radius_m - radius) <= tol]
    return sorted(fits, key=lambda p: abs(cell.parts[p].radius_m - radius))


def _read(
    objects: SceneObjects, i: int, cell: Cell, cfg: CellViewConfig, noisy: bool = False
) -> list[Sighting]:
    """The sighting(s) of object ``i``: the part seen, and a part it implies hidden under it."""
    x, y, top = (float(v) for v in objects.points[i])
    radius, floor = float(objects.radii[i]), float(objects.floors[i])
    shaft, distance = cell.nearest_shaft((x, y))
    if distance > cfg.fixture_radius_m:  # on the table
        for part in _fit_radius(radius, cell):
            height = cell.parts[part].height_m
            if abs(top - floor - height) <= cfg.height_tolerance_m:
                return [Sighting(part, None, "flat", (x, y), top, top - height, radius, i)]
        return [Sighting(None, None, "unknown", (x, y), top, None, radius, i)]
    # at a shaft: the bare shaft, or the part on it (the widest thing there is what is seen)
    bare = shaft.radius_m + cell.radius_tolerance_m
    if radius <= bare or (noisy and objects.spans[i] <= bare):  # noise widens the footprint, not the span
        return [Sighting(None, shaft.label, "bare", shaft.xy_m, top, None, radius, i)]
    fits = _fit_radius(radius, cell)
    if not fits:
        return [Sighting(None, shaft.label, "unknown", (x, y), top, None, radius, i)]
    part = fits[0]
    geometry = cell.parts[part]
    cloud = objects.clouds[i]
    off_axis = np.linalg.norm(cloud[:, :2] - np.asarray(shaft.xy_m), axis=1)
    ring = cloud[off_axis > shaft.radius_m + cfg.shaft_clearance_m, 2]
    ring_top = float(np.percentile(ring, 98)) if len(ring) else top
    rim = cloud[off_axis > geometry.hub_radius_m + cfg.shaft_clearance_m, 2] if geometry.stepped else ring
    if geometry.stepped and len(rim) >= 5:  # a gear's disc says where its bottom is, whatever is on top
        if noisy:  # the noise spreads hub points past the hub's radius: the disc's top is the bulk
            rim = rim[rim <= np.median(rim) + cell.level_tolerance_m]
        bottom = float(np.percentile(rim, 98)) - geometry.rim_height_m
    else:
        bottom = ring_top - geometry.height_m
    tol = cell.level_tolerance_m
    level, below = "unknown", None
    if abs(bottom - cell.base_z_m) <= tol:
        level = "down"
    elif bottom >= shaft.tip_z_m - tol:
        level = "tip"
    else:
        below = _part_of_height(bottom - cell.base_z_m, cell, exclude=part)
        level = f"on:{below}" if below else "unknown"
    out = [Sighting(part, shaft.label, level, (x, y), bottom + geometry.height_m, bottom, radius, i)]
    if below is not None:  # hidden under it
        out.insert(
            0,
            Sighting(
                below,
                shaft.label,
                "down",
                shaft.xy_m,
                bottom,
                cell.base_z_m,
                cell.parts[below].radius_m,
                i,
                hidden=True,
            ),
        )
    above = _part_of_height(ring_top - (bottom + geometry.height_m), cell, exclude=part)
    if above is not None and level != "unknown":  # something narrower sits on top of it
        top_of = bottom + geometry.height_m
        out.append(
            Sighting(
                above, shaft.label, f"on:{part}", (x, y), ring_top, top_of, cell.parts[above].radius_m, i
            )
        )
    return out


def _part_of_height(height: float, cell: Cell, exclude: str) -> str | None:
    """The other part whose height is ``height`` within the cell's level tolerance, or None."""
    tol = cell.level_tolerance_m
    fits = [p for p, g in cell.parts.items() if p != exclude and abs(g.height_m - height) <= tol]
    return min(fits, key=lambda p: abs(cell.parts[p].height_m - height)) if fits else None
