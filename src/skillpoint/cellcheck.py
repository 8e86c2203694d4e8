"""`skillpoint cell check`: is the camera's calibration good enough for the loop on this cell?

The arm parks out of view; a few captures of the scene camera (each fused from several frames,
`skillpoint.perception.fusion`) are registered against the cell file's table and fixtures
(`skillpoint.perception.calibration.register_camera`). The check reports how far each fixture is seen
from where the cell file puts it, before and after the correction the loop would apply, and refuses
the cell when the loop could not absorb it:

- a fixture not seen within the registration's search range (the calibration is off by more than
  that, or the cell file's shaft is not where it says);
- a fixture still farther than `RegistrationConfig.max_residual_m` from the cell file's after the
  correction (the fixtures disagree with each other: a shaft moved, a wrong cell file), which no
  camera correction takes out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from skillpoint.cell import Cell
from skillpoint.control import OPEN, drive, move_to
from skillpoint.perception.calibration import CameraCorrection, RegistrationConfig, register_camera
from skillpoint.perception.fusion import capture
from skillpoint.robot import Robot

PARK_TOLERANCE_M = 0.01
"""The arm is parked when its tool centre point is this close to the cell's home pose, metres."""


@dataclass(frozen=True)
class CellCheck:
    """The result of `check_cell`.

    Attributes:
        cell: the cell file's name.
        captures: one registration per capture.
        before_m: shaft label -> its median offset from the cell file over the captures, metres, before
            the correction.
        after_m: the same after it.
        problems: why the cell is refused; empty: the loop absorbs the calibration's error.
        config: the registration settings (search range, residual limit).
    """

    cell: str
    captures: tuple[CameraCorrection, ...]
    before_m: dict[str, float] = field(default_factory=dict)
    after_m: dict[str, float] = field(default_factory=dict)
    problems: tuple[str, ...] = ()
    config: RegistrationConfig = field(default_factory=RegistrationConfig)

    @property
    def ok(self) -> bool:
        """The loop can absorb the error."""
        return not self.problems

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "cell": self.cell,
            "ok": self.ok,
            "problems": list(self.problems),
            "fixture_offset_before_mm": {k: round(v * 1000, 2) for k, v in self.before_m.items()},
            "fixture_offset_after_mm": {k: round(v * 1000, 2) for k, v in self.after_m.items()},
            "max_residual_mm": self.config.max_residual_m * 1000,
            "search_mm": self.config.search_m * 1000,
            "captures": [c.to_dict() for c in self.captures],
        }


def park(robot: Robot, cell: Cell) -> None:
    """Move the tool centre point to the cell's home pose (out of the camera's view), gripper open."""
    home = np.asarray(cell.home_pose, float)
    if np.linalg.norm(robot.tcp_pose()[:3] - home[:3]) > PARK_TOLERANCE_M:
        drive(robot, move_to(robot, home, OPEN, cell.travel_z_m))


def check_cell(
    robot: Robot, cell: Cell, captures: int = 3, frames: int = 5, config: RegistrationConfig | None = None
) -> CellCheck:
    """Park, capture ``captures`` times (``frames`` frames each), register each; the verdict.

    Args:
        robot: the robot (its scene camera and arm).
        cell: the cell file's geometry (its table height and shafts are what the camera is checked on).
        captures: registrations whose per-fixture medians are reported.
        frames: depth frames fused per capture.
        config: registration settings.
    """
    cfg = config or RegistrationConfig()
    park(robot, cell)
    found = []
    for _ in range(captures):
        images = capture(robot, frames)
        if images.depth is None or images.camera is None:
            return CellCheck(cell.name, (), problems=("the robot's scene camera gives no depth or model",))
        found.append(register_camera(images.depth, images.camera, cell, images.depth_frames, cfg))

    def median(table: str) -> dict[str, float]:
        out = {}
        for label in cell.shafts:
            seen = [math.hypot(*getattr(c, table)[label]) for c in found if label in getattr(c, table)]
            if seen:
                out[label] = float(np.median(seen))
        return out

    before, after = median("before"), median("after")
    problems = []
    missing = sorted(set(cell.shafts) - set(before))
    if missing:
        problems.append(
            f"not seen within {cfg.search_m * 1000:.0f} mm of where the cell file puts it: "
            f"{', '.join(missing)} (the calibration is off by more than that, or the cell file's "
            "shaft position is wrong)"
        )
    for label, off in after.items():
        if off > cfg.max_residual_m:
            problems.append(
                f"the {label} is {off * 1000:.1f} mm from the cell file's after the camera correction, "
                f"{(off - cfg.max_residual_m) * 1000:.1f} mm more than the "
                f"{cfg.max_residual_m * 1000:.0f} mm the loop absorbs: the fixtures disagree with each other "
                "(re-measure the shafts' xy_m)"
            )
    return CellCheck(cell.name, tuple(found), before, after, tuple(problems), cfg)
