"""Move: drive the gripper to a located marker point plus the skill's z-offset (scripted motion).

A target outside the workspace raises `WorkspaceError` before anything moves.
"""

from __future__ import annotations

import numpy as np

from skillpoint import control
from skillpoint.control import StepCallback
from skillpoint.errors import WorkspaceError
from skillpoint.robot import Robot
from skillpoint.sim import constants as C
from skillpoint.skills.spec import get_skill_spec


def check_workspace(pose: np.ndarray) -> None:
    """Raise `WorkspaceError` if a tool-centre-point position lies outside the workspace box."""
    xyz = np.asarray(pose, float)[:3]
    lo, hi = np.asarray(C.WORKSPACE_LOW), np.asarray(C.WORKSPACE_HIGH)
    if not np.all(np.isfinite(xyz)) or np.any(xyz < lo) or np.any(xyz > hi):
        raise WorkspaceError(
            f"target ({xyz[0]:.3f}, {xyz[1]:.3f}, {xyz[2]:.3f}) m is outside the workspace "
            f"x [{lo[0]}, {hi[0]}], y [{lo[1]}, {hi[1]}], z [{lo[2]}, {hi[2]}]; refused, not driven to"
        )


def approach_pose(skill: str, point: np.ndarray, yaw: float) -> np.ndarray:
    """The pose Move goes to for ``skill``: the marker's 3-D point raised by the skill's z-offset."""
    point = np.asarray(point, float).reshape(3)
    pose = np.array([point[0], point[1], point[2] + get_skill_spec(skill).z_offset_m, yaw])
    check_workspace(pose)
    return pose


def move(robot: Robot, pose: np.ndarray, grip: float, on_step: StepCallback | None = None) -> int:
    """Execute Move to ``pose`` (x, y, z, yaw) through the robot's actions; returns the steps taken.

    Args:
        robot: the robot.
        pose: the target tool-centre-point pose.
        grip: the gripper command to keep (`skillpoint.control.CLOSE` while holding a part).
        on_step: called after every control step.

    Raises:
        WorkspaceError: ``pose`` is outside the workspace (nothing moves).
    """
    check_workspace(pose)
    return control.drive(robot, control.move_to(robot, np.asarray(pose, float), grip), on_step)
