"""Stepping a robot through a sequence of actions: the one loop every motion goes through.

Move, the scripted and learned skills, ``init``, the skill hand-over and the scene export all drive
the robot with `drive`, so a per-step hook (trace, video) and a step budget work the same everywhere.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

from skillpoint.robot import Robot

StepCallback = Callable[[dict[str, Any]], None]
"""Called after every control step with ``{"obs", "action", "info"}`` (for traces and videos)."""


def drive(
    robot: Robot,
    actions: Iterable[np.ndarray],
    on_step: StepCallback | None = None,
    max_steps: int | None = None,
) -> int:
    """Step ``robot`` through ``actions`` (a list or a generator that reads the robot as it goes).

    Args:
        robot: the robot.
        actions: ``(5,)`` actions in [-1, 1].
        on_step: called after each step with the observation, the action and the step's info.
        max_steps: stop after this many steps (None: run the actions out).

    Returns:
        The number of steps taken.
    """
    n = 0
    for action in itertools.islice(actions, max_steps):  # never draws an action past the budget
        obs, _, _, _, info = robot.step(action)
        n += 1
        if on_step is not None:
            on_step({"obs": obs, "action": action, "info": info})
    return n


# --- scripted motions (Move, init, parking): proportional steps through the action interface ------

OPEN, CLOSE = -1.0, 1.0
"""Gripper commands: fully open, closed."""
TRAVEL_Z = 0.12
"""Tool-centre-point height for moves between places (clears every part), metres."""
GAIN = 0.8
"""Fraction of the remaining pose error commanded per step in free-space motions."""
TOL_M = 0.002
"""Position tolerance for reaching a waypoint, metres."""


def p_action(
    robot: Robot, target: np.ndarray, grip: float, gain: float = GAIN, max_step_m: float | None = None
) -> np.ndarray:
    """One proportional step from the measured pose toward ``target`` (x, y, z, yaw), as an action."""
    err = np.asarray(target, float) - robot.tcp_pose()
    err[3] = (err[3] + math.pi) % (2 * math.pi) - math.pi
    step = gain * err
    limit = min(max_step_m or robot.max_delta_m, robot.max_delta_m)
    step[:3] = np.clip(step[:3], -limit, limit)
    a = np.empty(5, np.float32)
    a[:3] = step[:3] / robot.max_delta_m
    a[3] = np.clip(step[3] / robot.max_delta_yaw_rad, -1.0, 1.0)
    a[4] = grip
    return a


def reach(
    robot: Robot,
    target: np.ndarray,
    grip: float,
    max_steps: int = 40,
    max_step_m: float | None = None,
    gain: float = GAIN,
    tol_m: float = TOL_M,
) -> Iterator[np.ndarray]:
    """Step toward ``target`` until within ``tol_m`` (or ``max_steps``)."""
    target = np.asarray(target, float)
    for _ in range(max_steps):
        if np.linalg.norm(target[:3] - robot.tcp_pose()[:3]) < tol_m:
            return
        yield p_action(robot, target, grip, gain, max_step_m)


def hold(steps: int, grip: float) -> Iterator[np.ndarray]:
    """Keep the current pose for ``steps`` steps with the given gripper command."""
    for _ in range(steps):
        a = np.zeros(5, np.float32)
        a[4] = grip
        yield a


def move_to(
    robot: Robot,
    pose: np.ndarray,
    grip: float,
    travel_z: float = TRAVEL_Z,
    gain: float = GAIN,
    tol_m: float = TOL_M,
) -> Iterator[np.ndarray]:
    """Move: rise to the travel height, cross over, descend to ``pose`` (x, y, z, yaw)."""
    pose = np.asarray(pose, float)
    here = robot.tcp_pose()
    up = max(travel_z, here[2], pose[2])
    if np.linalg.norm(pose[:2] - here[:2]) > 0.01:
        yield from reach(robot, np.array([*here[:2], up, here[3]]), grip, 20, None, gain, tol_m)
        yield from reach(robot, np.array([*pose[:2], up, pose[3]]), grip, 40, None, gain, tol_m)
    yield from reach(robot, pose, grip, 30, None, gain, tol_m)


# --- what the gripper holds, as the robot itself can tell -----------------------------------------

HOLDING_OPENING_M = (0.002, 0.043)
"""Finger openings (m) between which the gripper is closed *on something*: closed on nothing the jaws
meet (< 2 mm), a hub held in the V-jaws leaves 3.8 mm, and fully open is 45 mm."""


def closed_on_part(robot: Robot) -> bool:
    """Robot-side: the fingers have stopped on an object (neither met nor fully open)."""
    lo, hi = HOLDING_OPENING_M
    return lo < robot.gripper_opening() < hi
