"""Look closer: re-locate a part from the wrist camera's close-up depth, above where it was located.

The scene camera sees the cell from half a metre: a located part can be some millimetres off, more
with a noisy camera or a calibration error, and a learned pick handed over that far off may close on
nothing. After such a failure the loop moves the gripper above the located point (`hover_pose`), where
the wrist camera (on its bracket behind the fingers) looks down past the fingertips at the part from
about 12 cm, and finds the raised objects in that depth image (`skillpoint.perception.locate.find_objects`).
The object whose top is nearest the located point, within `CloserConfig.max_shift_m` in x and y and
`CloserConfig.max_dz_m` in height, is the part: its top's centre is the new target. The fingers, which
the wrist camera also sees, stand far above any part: what is higher than that is cut off the map.

Only the robot's own camera is read (`skillpoint.robot.Robot.camera_view`): what a real cell with a
wrist-mounted RGB-D camera (e.g. a RealSense D405) has.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from skillpoint.cell import Cell
from skillpoint.perception.locate import SegmentConfig, find_objects, snap_to_fixture
from skillpoint.types import CameraView


@dataclass(frozen=True)
class CloserConfig:
    """How the loop looks closer.

    Attributes:
        camera: the camera that looks (the wrist camera).
        size: its image size, pixels (square).
        hover_m: the gripper hovers this far above the located point: the wrist camera looks at the
            point 6 cm below the tool centre point, from 10 cm behind and 4 cm above it.
        max_shift_m: the object found must lie within this distance (x, y) of the located point.
        max_dz_m: and its top within this height of it (the fingers are far above).
    """

    camera: str = "wrist"
    size: int = 160
    hover_m: float = 0.06
    max_shift_m: float = 0.03
    max_dz_m: float = 0.015

    def __post_init__(self) -> None:
        if not 32 <= self.size <= 640:
            raise ValueError(f"size must be in [32, 640] pixels, got {self.size}")
        if (
            not 0.02 <= self.hover_m <= 0.2
            or not 0 < self.max_shift_m <= 0.06
            or not 0 < self.max_dz_m <= 0.05
        ):
            raise ValueError(f"closer-look distances out of range: {self}")


@dataclass(frozen=True)
class CloserLook:
    """What the closer look found.

    Attributes:
        point: (3,) the part's top centre seen from close up, or None when nothing fit.
        before: (3,) the point it started from.
        note: one sentence for the trace (how far it moved the target, or why it kept it).
    """

    point: np.ndarray | None
    before: np.ndarray
    note: str

    @property
    def shift_mm(self) -> float:
        """How far (x, y) the closer look moved the target, mm (0 when it found nothing)."""
        if self.point is None:
            return 0.0
        return float(np.linalg.norm(self.point[:2] - self.before[:2]) * 1000)


def hover_pose(point: np.ndarray, yaw: float, config: CloserConfig | None = None) -> np.ndarray:
    """The pose (x, y, z, yaw) from which the wrist camera looks at ``point``."""
    cfg = config or CloserConfig()
    p = np.asarray(point, float)
    return np.array([p[0], p[1], p[2] + cfg.hover_m, yaw])


def relocate(
    view: CameraView, point: np.ndarray, cell: Cell | None = None, config: CloserConfig | None = None
) -> CloserLook:
    """The part nearest ``point`` in a close-up depth ``view`` (the module docstring).

    A part standing at one of the cell's fixtures is put on the fixture's axis, as the scene
    camera's locate does.
    """
    cfg = config or CloserConfig()
    before = np.asarray(point, float).reshape(3)
    if view.depth is None:
        return CloserLook(None, before, f"the {cfg.camera} camera gives no depth: the target is kept")
    # nothing higher than a part at the point can be it: the fingers in view are cut off the map
    cap = {"max_height_m": float(before[2] + cfg.max_dz_m)}
    segment = SegmentConfig.for_cell(cell, **cap) if cell is not None else SegmentConfig(**cap)
    objects = find_objects(view.depth, view.camera, segment)
    best, best_d = None, np.inf
    for top in objects.points:
        d = float(np.linalg.norm(top[:2] - before[:2]))
        if d <= cfg.max_shift_m and abs(top[2] - before[2]) <= cfg.max_dz_m and d < best_d:
            best, best_d = np.asarray(top, float), d
    if best is None:
        return CloserLook(
            None, before, f"the {cfg.camera} camera saw no part within {cfg.max_shift_m * 1000:.0f} mm: kept"
        )
    found = CloserLook(snap_to_fixture(best, cell, segment), before, "")
    return replace(found, note=f"re-located from the {cfg.camera} camera, {found.shift_mm:.1f} mm away")
