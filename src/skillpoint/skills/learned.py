"""Learned skills: a Diffusion Policy checkpoint per primitive, run for the primitive's fixed steps."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from skillpoint.errors import CheckpointError
from skillpoint.sim.env import GearAssemblyEnv
from skillpoint.skills.base import SkillResult, StepCallback
from skillpoint.skills.outcome import skill_outcome
from skillpoint.skills.spec import get_skill_spec


def with_relative_pose(obs: dict[str, np.ndarray], start_pose: np.ndarray) -> dict[str, np.ndarray]:
    """Add ``ee_pose_rel`` (pose minus the skill's first pose, yaw wrapped), as recorded in the demos."""
    rel = obs["ee_pose"].astype(np.float64) - start_pose
    rel[3] = (rel[3] + math.pi) % (2 * math.pi) - math.pi
    return {**obs, "ee_pose_rel": rel.astype(np.float32)}


@dataclass
class LearnedSkill:
    """A primitive executed by a trained policy (`skillpoint.policy.load_policy`)."""

    name: str
    checkpoint: Path
    kind: Literal["scripted", "learned"] = "learned"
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

    def run(self, env: GearAssemblyEnv, on_step: StepCallback | None = None) -> SkillResult:
        """Run the policy from the current state for the skill's step count and check the outcome."""
        spec = get_skill_spec(self.name)
        policy = self.policy
        policy.reset()
        gear_before = env.held_gear()
        obs = env.policy_observation()
        start = obs["ee_pose"].astype(np.float64)
        poses = []
        for _ in range(spec.steps):
            action = np.asarray(policy.select_action(with_relative_pose(obs, start)), dtype=np.float32)
            obs, _, _, _, info = env.step(np.clip(action, -1.0, 1.0))
            poses.append(env.tcp_pose())
            if on_step is not None:
                on_step({"obs": obs, "action": action, "info": info})
        gear = gear_before if self.name != "pick" else env.held_gear()
        ok, note = skill_outcome(env, self.name, gear)
        return SkillResult(ok, len(poses), np.asarray(poses).reshape(-1, 4), note)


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
