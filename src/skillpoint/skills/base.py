"""The skill interface: what the loop calls after Move, and what it gets back."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from skillpoint.sim.env import GearAssemblyEnv

StepCallback = Callable[[dict[str, Any]], None]
"""Called after every control step with ``{"obs", "action", "info"}`` (for traces and videos)."""


@dataclass(frozen=True, eq=False)
class SkillResult:
    """What running one skill did.

    Attributes:
        success: the skill's post-condition held (see `skillpoint.skills.outcome`).
        steps: control steps executed.
        trajectory: (steps, 4) tool-centre-point poses after each step.
        note: a sentence for the history shown to the reasoner.
    """

    success: bool
    steps: int
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    note: str = ""


class Skill(Protocol):
    """One executable primitive (after the robot has been moved near its target)."""

    name: str
    kind: Literal["scripted", "learned"]

    def run(self, env: GearAssemblyEnv, on_step: StepCallback | None = None) -> SkillResult:
        """Run the primitive for its fixed number of steps from wherever Move left the gripper."""
        ...
