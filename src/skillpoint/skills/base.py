"""The skill interface: what the loop calls after Move, and what it gets back."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from skillpoint.control import StepCallback, drive
from skillpoint.robot import Robot
from skillpoint.types import SceneImages


@dataclass(frozen=True, eq=False)
class SkillRun:
    """What running one skill did (whether it worked is the outcome check's call).

    Attributes:
        steps: control steps executed.
        trajectory: (steps, 4) tool-centre-point poses after each step.
    """

    steps: int
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))


@dataclass(frozen=True)
class SkillOutcome:
    """Whether a skill achieved its post-condition, and what the gripper holds afterwards.

    Attributes:
        success: the post-condition held (pick: the intended part is in the gripper; insert: it is
            seated and released; place: it is down and released).
        note: one sentence for the history shown to the reasoner (names what really happened, e.g.
            which gear a wrong grasp took).
        holding: the label of the part in the gripper afterwards, or None: the one truth the agent
            and its reasoners use for "holding".
        location: where the part a place or insert moved ended up (the label of the shaft it is on),
            or None when it is not on a shaft.
        certain: False when the observation could not tell (the part not seen, a level that fits no
            part, fingers closed on something no part is missing for): the agent looks again
            before it acts on the reading (`skillpoint.agent.AgentConfig.look_again`).
    """

    success: bool
    note: str
    holding: str | None = None
    location: str | None = None
    certain: bool = True


@dataclass(frozen=True, eq=False)
class Evidence:
    """What the robot observed around one skill, for a judge to decide what it did.

    Attributes:
        before: the Stage-1 images (with the current depth) the skill's decision was made on.
        after: the same, taken after the skill, with the gripper parked out of the camera's view.
        opening_m: the finger opening after the skill, metres.
        wrench: (6,) the wrist force (N) and torque (N m) after the skill.
        target: (3,) the point Move went to before the skill (the located marker), or None.
    """

    before: SceneImages
    after: SceneImages
    opening_m: float
    wrench: np.ndarray
    target: np.ndarray | None = None


class Skill(Protocol):
    """One executable primitive (after the robot has been moved near its target)."""

    name: str

    def run(self, robot: Robot, on_step: StepCallback | None = None) -> SkillRun:
        """Run the primitive for its fixed number of steps from wherever Move left the gripper."""
        ...


def execute(robot: Robot, actions: Iterable[np.ndarray], on_step: StepCallback | None = None) -> SkillRun:
    """Drive ``robot`` through ``actions`` and record the tool-centre-point trajectory."""
    poses: list[np.ndarray] = []

    def record(step: dict) -> None:
        poses.append(robot.tcp_pose())
        if on_step is not None:
            on_step(step)

    n = drive(robot, actions, record)
    return SkillRun(n, np.asarray(poses).reshape(-1, 4))
