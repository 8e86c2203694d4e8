"""Learned skills: a Diffusion Policy checkpoint per primitive, run for the primitive's fixed steps."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skillpoint.control import StepCallback
from skillpoint.errors import CheckpointError
from skillpoint.policy.view import policy_frame
from skillpoint.skills.base import SkillRun, execute
from skillpoint.skills.spec import get_skill_spec
from skillpoint.types import Robot


@dataclass
class LearnedSkill:
    """A primitive executed by a trained policy (`skillpoint.policy.load_policy`).

    It sees only what `skillpoint.types.Robot` gives: the policy cameras, the pose, the finger opening
    and the wrench (`skillpoint.policy.view.policy_frame`).
    """

    name: str
    checkpoint: Path
    _policy: Any = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.checkpoint = Path(self.checkpoint)
        get_skill_spec(self.name)

    @property
    def policy(self) -> Any:
        """The loaded policy (loaded on first use)."""
        if self._policy is None:
            from skillpoint.policy import load_policy

            self._policy = load_policy(self.checkpoint)
        return self._policy

    def run(self, robot: Robot, on_step: StepCallback | None = None) -> SkillRun:
        """Run the policy from the current state for the skill's step count.

        Each action is chosen from the observation the previous step returned (rendered once).
        """
        spec = get_skill_spec(self.name)
        policy = self.policy
        policy.reset()
        latest = robot.policy_observation()
        start = latest["ee_pose"].astype(np.float64)

        def actions() -> Iterator[np.ndarray]:
            for _ in range(spec.steps):
                action = np.asarray(policy.select_action(policy_frame(latest, start)), dtype=np.float32)
                yield np.clip(action, -1.0, 1.0)

        def observed(step: dict[str, Any]) -> None:
            nonlocal latest
            latest = step["obs"]
            if on_step is not None:
                on_step(step)

        return execute(robot, actions(), observed)


def learned_skills(
    root: str | Path, names: tuple[str, ...] = ("pick", "place", "insert")
) -> dict[str, LearnedSkill]:
    """One `LearnedSkill` per primitive from ``root/<name>`` checkpoint directories.

    Raises:
        CheckpointError: a primitive's checkpoint directory is missing (names the command that makes it).
    """
    root = Path(root)
    skills = {}
    for name in names:
        ckpt = root / name
        if not (ckpt / "config.json").is_file():
            raise CheckpointError(
                f"no checkpoint for {name!r} at {ckpt}; train one with: "
                f"skillpoint collect --skill {name} --out data/{name}.zarr && "
                f"skillpoint train --data data/{name}.zarr --out {ckpt}"
            )
        skills[name] = LearnedSkill(name, ckpt)
    return skills
