"""The robot cell as data: its parts, fixtures, table spots, heights, home pose and workspace.

Everything the loop knows about the cell's geometry comes from a `Cell`, never from simulator
constants: the observed judge reads part identities and levels from the depth image against
``parts`` and ``shafts`` (`skillpoint.perception.cellview`), the locate matches location markers to
the fixtures, Move refuses targets outside ``workspace``. The simulator describes its own cell
(`skillpoint.sim.env.GearAssemblyEnv.cell`); a real cell writes the same data in a cell file.

Units are metres and radians, in the world frame of the scene camera's extrinsics: +z up, the table
top at ``table_z_m``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from skillpoint.errors import ConfigError


@dataclass(frozen=True)
class PartGeometry:
    """One part type as the depth camera sees it.

    Attributes:
        label: the name the pointer is asked for (``"large gear"``).
        radius_m: outer radius seen from above (a gear's tooth tips, a ring's outer wall).
        height_m: bottom face to top face.
        hub_radius_m: radius where the fingers close on it (a gear's hub).
        rim_height_m: how tall it is beyond its hub, bottom face to the top of its rim (a gear's toothed
            disc); 0: as tall as ``height_m`` everywhere (a plain ring).
    """

    label: str
    radius_m: float
    height_m: float
    hub_radius_m: float
    rim_height_m: float = 0.0

    def __post_init__(self) -> None:
        if not (0 < self.hub_radius_m <= self.radius_m < 0.5 and 0 < self.height_m < 0.5):
            raise ConfigError(
                f"part {self.label!r}: need 0 < hub_radius_m <= radius_m < 0.5 and 0 < height_m < 0.5, "
                f"got {self.hub_radius_m}, {self.radius_m}, {self.height_m}"
            )
        if not 0 <= self.rim_height_m <= self.height_m:
            raise ConfigError(
                f"part {self.label!r}: rim_height_m must be in [0, height_m], got {self.rim_height_m}"
            )

    @property
    def stepped(self) -> bool:
        """A rim lower than its hub (a gear): its bottom is read from the rim's height."""
        return 0 < self.rim_height_m < self.height_m and self.hub_radius_m < self.radius_m


@dataclass(frozen=True)
class Shaft:
    """A fixture parts go onto.

    Attributes:
        label: its name (``"left shaft"``).
        xy_m: its axis, world x and y.
        radius_m: its radius.
        tip_z_m: the height of its tip.
    """

    label: str
    xy_m: tuple[float, float]
    radius_m: float
    tip_z_m: float


@dataclass(frozen=True)
class Cell:
    """The geometry of one cell (see the module docstring).

    Attributes:
        name: what the cell is (``sim:gear-3``, ``lab-bench-2``).
        parts: label -> the geometry of each part type the task uses.
        shafts: label -> each fixture.
        spots: label -> (x, y) of each marked table spot (where ``place`` puts a part down).
        table_z_m: height of the table top.
        base_z_m: height of the surface the shafts stand on (the base plate's top).
        home_pose: (x, y, z, yaw) of the tool centre point where it parks, clear of the camera's view.
        workspace_low: (x, y, z) lower corner of the box the tool centre point may be driven in.
        workspace_high: (x, y, z) upper corner.
        travel_z_m: tool-centre-point height for moves between places (clears every part).
        max_part_z_m: nothing on the cell is higher than this (points above are the robot).
        work_area_m: (x_min, y_min, x_max, y_max) the table region the depth map covers.
        stack_levels: which parts go under which (lower label -> upper label), when parts stack.
        holding_opening_m: (low, high) finger openings between which the gripper is closed on
            something: below, the jaws met (nothing held); above, it is open.
    """

    name: str
    parts: Mapping[str, PartGeometry]
    shafts: Mapping[str, Shaft]
    spots: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    table_z_m: float = 0.0
    base_z_m: float = 0.0
    home_pose: tuple[float, float, float, float] = (0.0, 0.0, 0.2, 0.0)
    workspace_low: tuple[float, float, float] = (-0.3, -0.3, 0.0)
    workspace_high: tuple[float, float, float] = (0.3, 0.3, 0.3)
    travel_z_m: float = 0.12
    max_part_z_m: float = 0.08
    work_area_m: tuple[float, float, float, float] = (-0.5, -0.5, 0.5, 0.5)
    stack_levels: Mapping[str, str] = field(default_factory=dict)
    holding_opening_m: tuple[float, float] = (0.002, 0.043)

    def __post_init__(self) -> None:
        for name, table in (("parts", self.parts), ("shafts", self.shafts)):
            if not table:
                raise ConfigError(f"cell {self.name!r}: {name} is empty")
            wrong = [k for k, v in table.items() if v.label != k]
            if wrong:
                raise ConfigError(f"cell {self.name!r}: {name} keys must be their labels; {wrong} are not")
        if not all(lo < hi for lo, hi in zip(self.workspace_low, self.workspace_high, strict=True)):
            raise ConfigError(
                f"cell {self.name!r}: workspace_low {self.workspace_low} must be below workspace_high"
            )
        for lower, upper in self.stack_levels.items():
            if lower not in self.parts or upper not in self.parts:
                raise ConfigError(
                    f"cell {self.name!r}: stack_levels names an unknown part ({lower} -> {upper})"
                )

    # --- thresholds derived from the part table (each with its unit and origin) --------------------

    @property
    def radius_tolerance_m(self) -> float:
        """Half the smallest gap between two radii a part or a bare shaft can show, metres.

        A footprint is read as the part whose radius is nearest, and only within this of it: with
        gears of 16/23/30 mm, a 9 mm ring and 4.5 mm shafts, 2.25 mm (the ring-shaft gap halves).
        Kept to [1.5, 5] mm.
        """
        radii = sorted(
            {round(p.radius_m, 6) for p in self.parts.values()}
            | {round(s.radius_m, 6) for s in self.shafts.values()}
        )
        gaps = [b - a for a, b in itertools.pairwise(radii)]
        return min(max(min(gaps, default=0.01) / 2, 0.0015), 0.005)

    @property
    def level_tolerance_m(self) -> float:
        """Half the smallest height step that tells two levels of a part apart, metres (kept to [2, 5] mm).

        The steps are each part's height (a part on another) and the tip above the base (a part resting
        on a shaft's tip instead of going down it): 10 mm ring, 20 mm shaft above the plate, so 5 mm.
        """
        steps = [p.height_m for p in self.parts.values()]
        steps += [s.tip_z_m - self.base_z_m for s in self.shafts.values()]
        return min(max(min(steps) / 2, 0.002), 0.005)

    def part(self, label: str) -> PartGeometry:
        """The part called ``label``; a `ConfigError` listing the cell's parts otherwise."""
        try:
            return self.parts[label]
        except KeyError:
            raise ConfigError(
                f"cell {self.name!r} has no part {label!r}; parts: {', '.join(self.parts)}"
            ) from None

    def nearest_shaft(self, xy: tuple[float, float]) -> tuple[Shaft, float]:
        """The shaft nearest a point, and its horizontal distance, metres."""
        best = min(self.shafts.values(), key=lambda s: math.dist(s.xy_m, xy))
        return best, math.dist(best.xy_m, xy)

    def goal_level_z(self, label: str) -> float:
        """Height of a part's bottom face seated at its goal: the base, plus every part under it."""
        z, part = self.base_z_m, label
        below = {upper: lower for lower, upper in self.stack_levels.items()}
        while part in below:
            part = below[part]
            z += self.parts[part].height_m
        return z

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-ready form."""
        return {
            "name": self.name,
            "parts": {k: vars(v) for k, v in self.parts.items()},
            "shafts": {k: {**vars(v), "xy_m": list(v.xy_m)} for k, v in self.shafts.items()},
            "spots": {k: list(v) for k, v in self.spots.items()},
            "table_z_m": self.table_z_m,
            "base_z_m": self.base_z_m,
            "home_pose": list(self.home_pose),
            "workspace_low": list(self.workspace_low),
            "workspace_high": list(self.workspace_high),
            "travel_z_m": self.travel_z_m,
            "max_part_z_m": self.max_part_z_m,
            "work_area_m": list(self.work_area_m),
            "stack_levels": dict(self.stack_levels),
            "holding_opening_m": list(self.holding_opening_m),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Cell:
        """Inverse of `to_dict`; a missing or malformed field is a `ConfigError` naming it."""
        try:
            parts = {
                k: PartGeometry(label=k, **{f: v[f] for f in ("radius_m", "height_m", "hub_radius_m")})
                for k, v in data["parts"].items()
            }
            shafts = {
                k: Shaft(
                    label=k, xy_m=tuple(v["xy_m"]), radius_m=float(v["radius_m"]), tip_z_m=float(v["tip_z_m"])
                )
                for k, v in data["shafts"].items()
            }
            kwargs = {
                k: tuple(data[k])
                for k in ("home_pose", "workspace_low", "workspace_high", "work_area_m", "holding_opening_m")
                if k in data
            }
            floats = {
                k: float(data[k])
                for k in ("table_z_m", "base_z_m", "travel_z_m", "max_part_z_m")
                if k in data
            }
            return cls(
                name=str(data.get("name", "cell")),
                parts=parts,
                shafts=shafts,
                spots={k: tuple(v) for k, v in data.get("spots", {}).items()},
                stack_levels=dict(data.get("stack_levels", {})),
                **kwargs,
                **floats,
            )
        except KeyError as exc:
            raise ConfigError(f"cell description lacks the field {exc}") from None
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"cell description has a malformed field: {exc}") from None
