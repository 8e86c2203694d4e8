"""The world boundary: `Robot`, what the agent and the skills may touch of a robot cell.

LeRobot's ``robots/`` analogue: one protocol, implemented by the simulator
(`skillpoint.sim.env.GearAssemblyEnv`) and by a real cell (its driver), in this process or behind a
server. Everything the loop decides with comes through it; what only a simulator knows sits behind
`skillpoint.sim.oracle.SimTruth`.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Any, Protocol, runtime_checkable

import numpy as np

from skillpoint.cell import Cell
from skillpoint.photos import Photos
from skillpoint.types import CameraView, SceneImages

StepResult = tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]
"""What `Robot.step` returns (Gymnasium's ``obs, reward, terminated, truncated, info``)."""


@runtime_checkable
class Robot(Protocol):
    """The world as the agent and the skills may use it: a robot cell set up for one task.

    This is everything the loop and a learned skill touch (`tests/test_robot_boundary.py` fails when
    the loop touches anything else). What the simulator knows besides (true part poses, which gear
    the finger pads touch, the next ground-truth step) is not here: it sits behind
    `skillpoint.sim.oracle.SimTruth`, which only oracles, benches and success checks use. A real robot
    implements this protocol; `skillpoint.sim.env.GearAssemblyEnv` is the simulated one.
    """

    control_hz: float
    """Rate of `step`, Hz."""
    max_delta_m: float
    """Translation commanded by an action component of 1.0, metres."""
    max_delta_yaw_rad: float
    """Rotation commanded by an action component of 1.0, radians."""

    def step(self, action: np.ndarray) -> StepResult:
        """Apply one ``(dx, dy, dz, dyaw, grip)`` action in [-1, 1] and wait for the next control tick."""
        ...

    def policy_observation(self) -> dict[str, np.ndarray]:
        """The policy's observation now (the dict `step` returns), with every policy camera.

        ``wrist``/``front``/``side`` images, ``ee_pose``, ``gripper``, ``wrench``.
        """
        ...

    def select_cameras(self, cameras: Collection[str] | None) -> tuple[str, ...] | None:
        """Which policy cameras the observations of the next `step` calls carry; returns the previous choice.

        None: every camera (the default); ``()``: none. The loop selects none while it moves, and a
        learned skill selects its policy's cameras only for the steps whose images feed a prediction
        (`skillpoint.policy.view.cameras_for_next_step`), so a simulator renders, and a real cell
        reads, only the frames a policy uses. A robot may carry more cameras than selected (a driver
        that always returns every frame is correct); `policy_observation` carries every camera.
        """
        ...

    def tcp_pose(self) -> np.ndarray:
        """(4,) measured tool-centre-point x, y, z (m) and yaw (rad)."""
        ...

    def gripper_opening(self) -> float:
        """Distance between the finger pads, metres."""
        ...

    def wrench(self) -> np.ndarray:
        """(6,) wrist force (N) and torque (N m)."""
        ...

    def scene_images(self) -> SceneImages:
        """The three Stage-1 images.

        ``current`` is observed now (with depth and camera); ``goal`` and ``object`` are the task's.
        """
        ...

    def camera_view(self, camera: str, size: tuple[int, int]) -> CameraView:
        """One camera's RGB image, metric depth and model at ``size`` (e.g. the wrist camera close up)."""
        ...

    def snapshot(self, size: tuple[int, int]) -> np.ndarray:
        """An RGB frame of the scene camera at ``size`` (for the episode video)."""
        ...

    def instruction(self) -> str:
        """The task in words (the names of its parts and places are the cell's: `cell`)."""
        ...

    def cell(self) -> Cell:
        """The cell's geometry: parts, shafts, table spots, heights, home, workspace (a cell file's data).

        Its names are the task's: the parts (in assembly order), the shafts then the table spots (the
        locations), the spots (the targets of ``place``) and which part stacks under which.
        """
        ...

    def connect(self) -> None:
        """Get ready to move (open the connection to the arm, home the gripper); idempotent."""
        ...

    def close(self) -> None:
        """Release the robot (stop, disconnect); idempotent."""
        ...


class WithCell:
    """A `Robot` whose cell and task images come from files: a cell file and photos (a real cell's).

    Everything else goes to the wrapped robot.

    Args:
        robot: the robot.
        cell: the cell to report instead of the robot's own (a cell file), or None.
        photos: goal / object images (and goal depth) to put in every `Robot.scene_images`.
    """

    def __init__(self, robot: Robot, cell: Cell | None = None, photos: Photos | None = None) -> None:
        self._robot = robot
        self._cell = cell
        self._photos = photos or Photos()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._robot, name)

    def cell(self) -> Cell:
        """The cell file's cell, else the robot's."""
        return self._cell if self._cell is not None else self._robot.cell()

    def scene_images(self) -> SceneImages:
        """The robot's current image and depth, with the photographed goal and object images."""
        own = self._robot.scene_images()
        p = self._photos
        images = dict(own.images)
        if p.object is not None:
            images["object"] = p.object
        if p.goal is not None:
            images["goal"] = p.goal
        goal_depth = (
            p.goal_depth if p.goal_depth is not None else (None if p.goal is not None else own.goal_depth)
        )
        camera = (
            own.camera if own.camera is not None else (self._cell.camera if self._cell is not None else None)
        )
        own_goal = goal_depth is own.goal_depth
        return SceneImages(
            images=images,
            depth=own.depth,
            camera=camera,
            goal_depth=goal_depth,
            depth_frames=own.depth_frames,
            goal_depth_frames=own.goal_depth_frames if own_goal else 1,
        )
