"""Move: drive the gripper to a located marker point plus the skill's z-offset (scripted motion).

A target outside the workspace raises `WorkspaceError` before anything moves.
"""

from __future__ import annotations

import numpy as np

from skillpoint import control
from skillpoint.control import StepCallback
from skillpoint.errors import WorkspaceError
from skillpoint.robot import Robot
from skillpoint.skills.spec import get_skill_spec

Workspace = tuple[tuple[float, float, float], tuple[float, float, float]]
"""(low, high) corners of the box the tool centre point may be driven in, world metres."""


def sim_workspace() -> Workspace:
    """The simulated cell's box, the default where no box is given.

    The loop passes its robot's (`skillpoint.cell.Cell.workspace_low` / ``high``); the simulator's
    constants are imported only here, so the loop path never loads the simulator package (a client of
    a remote robot has no MuJoCo).
    """
    from skillpoint.sim import constants as C

    return (C.WORKSPACE_LOW, C.WORKSPACE_HIGH)


def check_workspace(pose: np.ndarray, workspace: Workspace | None = None) -> None:
    """Raise `WorkspaceError` if a tool-centre-point position lies outside the workspace box.

    Args:
        pose: (x, y, z[, yaw]) the target.
        workspace: (low, high) of the box; None: the simulated cell's.
    """
    low, high = workspace or sim_workspace()
    xyz = np.asarray(pose, float)[:3]
    lo, hi = np.asarray(low), np.asarray(high)
    if not np.all(np.isfinite(xyz)) or np.any(xyz < lo) or np.any(xyz > hi):
        raise WorkspaceError(
            f"target ({xyz[0]:.3f}, {xyz[1]:.3f}, {xyz[2]:.3f}) m is outside the workspace "
            f"x [{lo[0]}, {hi[0]}], y [{lo[1]}, {hi[1]}], z [{lo[2]}, {hi[2]}]; refused, not driven to"
        )


def approach_pose(
    skill: str, point: np.ndarray, yaw: float, workspace: Workspace | None = None
) -> np.ndarray:
    """The pose Move goes to for ``skill``: the marker's 3-D point raised by the skill's z-offset.

    Raises:
        WorkspaceError: it lies outside ``workspace`` (None: the simulated cell's).
    """
    point = np.asarray(point, float).reshape(3)
    pose = np.array([point[0], point[1], point[2] + get_skill_spec(skill).z_offset_m, yaw])
    check_workspace(pose, workspace)
    return pose


def move(
    robot: Robot,
    pose: np.ndarray,
    grip: float,
    on_step: StepCallback | None = None,
    workspace: Workspace | None = None,
    travel_z: float = control.TRAVEL_Z,
) -> int:
    """Execute Move to ``pose`` (x, y, z, yaw) through the robot's actions; returns the steps taken.

    Args:
        robot: the robot.
        pose: the target tool-centre-point pose.
        grip: the gripper command to keep (`skillpoint.control.CLOSE` while holding a part).
        on_step: called after every control step.
        workspace: (low, high) of the box the target must lie in; None: the simulated cell's.
        travel_z: the height the gripper crosses the cell at.

    Raises:
        WorkspaceError: ``pose`` is outside the workspace (nothing moves).
    """
    check_workspace(pose, workspace)
    return control.drive(
        robot, control.move_to(robot, np.asarray(pose, float), grip, travel_z=travel_z), on_step
    )
