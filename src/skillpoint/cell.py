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
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from skillpoint.errors import ConfigError
from skillpoint.geometry import CameraModel
from skillpoint.sensor import IDEAL, DepthNoise

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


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

    def __post_init__(self) -> None:
        if len(self.xy_m) != 2 or not all(math.isfinite(v) for v in self.xy_m):
            raise ConfigError(f"shaft {self.label!r}: xy_m must be two finite numbers, got {self.xy_m!r}")
        if not 0 < self.radius_m < 0.1:
            raise ConfigError(f"shaft {self.label!r}: radius_m must be in (0, 0.1), got {self.radius_m}")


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
        camera: the scene camera (the Stage-1 images and their depth): intrinsics and extrinsics,
            or None when the robot reports its own with every image.
        camera_noise: the scene camera's stated errors (its datasheet's depth noise, holes, depth
            unit; a cell file's ``[camera.noise]`` table): the perception's tolerances grow with them
            (`skillpoint.perception.tolerances`). Default: an exact camera.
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
    camera: CameraModel | None = None
    camera_noise: DepthNoise = IDEAL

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
            **self._camera_table(),
        }

    def _camera_table(self) -> dict[str, Any]:
        """The ``camera`` table: the model, and its ``noise`` sub-table unless the camera is exact."""
        table = self.camera.to_dict() if self.camera is not None else {}
        if not self.camera_noise.exact:
            table["noise"] = self.camera_noise.to_dict()
        return {"camera": table} if table else {}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Cell:
        """Inverse of `to_dict`; a missing or malformed field is a `ConfigError` naming it."""
        try:
            parts = {
                k: PartGeometry(
                    label=k,
                    **{f: float(v[f]) for f in ("radius_m", "height_m", "hub_radius_m")},
                    rim_height_m=float(v.get("rim_height_m", 0.0)),
                )
                for k, v in data["parts"].items()
            }
            shafts = {
                k: Shaft(
                    label=k,
                    xy_m=tuple(float(x) for x in v["xy_m"]),
                    radius_m=float(v["radius_m"]),
                    tip_z_m=float(v["tip_z_m"]),
                )
                for k, v in data["shafts"].items()
            }
            kwargs = {
                k: tuple(float(v) for v in data[k])
                for k in ("home_pose", "workspace_low", "workspace_high", "work_area_m", "holding_opening_m")
                if k in data
            }
            floats = {
                k: float(data[k])
                for k in ("table_z_m", "base_z_m", "travel_z_m", "max_part_z_m")
                if k in data
            }
            table = dict(data.get("camera") or {})
            noise = DepthNoise.from_dict(table.pop("noise")) if "noise" in table else IDEAL
            camera = CameraModel.from_dict(table) if table else None
            return cls(
                name=str(data.get("name", "cell")),
                camera=camera,
                camera_noise=noise,
                parts=parts,
                shafts=shafts,
                spots={k: tuple(v) for k, v in data.get("spots", {}).items()},
                stack_levels=dict(data.get("stack_levels", {})),
                **kwargs,
                **floats,
            )
        except KeyError as exc:
            raise ConfigError(f"the cell description lacks the field {exc}") from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise ConfigError(f"the cell description has a malformed field: {exc}") from None


CELL_FIELDS = (
    "name",
    "parts",
    "shafts",
    "spots",
    "table_z_m",
    "base_z_m",
    "home_pose",
    "workspace_low",
    "workspace_high",
    "travel_z_m",
    "max_part_z_m",
    "work_area_m",
    "stack_levels",
    "holding_opening_m",
    "camera",
)
"""The top-level keys of a cell file."""


def load_cell(path: str | Path) -> Cell:
    """Read a cell file (TOML, the layout `save_cell` writes; docs/REAL_CELL.md describes it).

    Raises:
        ConfigError: no such file, invalid TOML, an unknown or missing field, or a value the cell
            refuses; the message names the file and the field.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(
            f"no cell file at {path}; write one with: skillpoint sim cell-file --out {path}"
        ) from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path} is not a readable TOML cell file: {exc}") from None
    unknown = sorted(set(data) - set(CELL_FIELDS))
    if unknown:
        raise ConfigError(f"{path}: unknown field(s) {unknown}; a cell file has {', '.join(CELL_FIELDS)}")
    try:
        return Cell.from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def save_cell(cell: Cell, path: str | Path) -> Path:
    """Write ``cell`` as a TOML cell file (atomically: a temporary file renamed into place)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = cell.to_dict()
    lines = [
        "# skillpoint cell file: the geometry of one robot cell (metres, radians, world frame: +z up).",
        "# camera.rotation is world-from-camera, columns = the camera's x, y, z axes; the camera looks",
        "# along -z with +y up (MuJoCo's convention); fx fy cx cy in pixels; distortion = OpenCV's",
        "# (k1, k2, p1, p2, k3).",
    ]
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    lines += [f"{k} = {_toml(v)}" for k, v in data.items() if k not in tables]
    for name, table in tables.items():
        nested = {k: v for k, v in table.items() if isinstance(v, dict)}
        flat = {k: v for k, v in table.items() if k not in nested}
        if flat or not nested:
            lines += ["", f"[{name}]", *(f"{_key(k)} = {_toml(v)}" for k, v in flat.items())]
        for key, sub in nested.items():
            lines += ["", f"[{name}.{_key(key)}]"]
            lines += [f"{_key(k)} = {_toml(v)}" for k, v in sub.items() if k != "label"]
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def _key(key: str) -> str:
    """A TOML key: bare when it can be, quoted otherwise (``"small gear"``)."""
    return key if key.replace("_", "").replace("-", "").isalnum() else _toml(key)


def _toml(value: Any) -> str:
    """One TOML value of a cell file: a number, a string, a bool, or a (nested) list of them."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    raise ConfigError(f"a cell file cannot hold {type(value).__name__} values")
