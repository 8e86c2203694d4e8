"""Learned skills: a Diffusion Policy checkpoint per primitive, run for the primitive's fixed steps."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skillpoint.control import StepCallback
from skillpoint.errors import CheckpointError, PolicyError
from skillpoint.policy.view import CAMERA_KEYS, cameras_for_next_step, policy_frame
from skillpoint.robot import Robot
from skillpoint.skills.base import SkillRun, execute
from skillpoint.skills.spec import get_skill_spec


@dataclass
class LearnedSkill:
    """A primitive executed by a trained policy (`skillpoint.policy.load_policy`).

    It sees only what `skillpoint.robot.Robot` gives: the policy cameras, the pose, the finger opening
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

        Each action is chosen from the observation the previous step returned (rendered once). The
        robot renders the policy's cameras only for the steps whose images feed a prediction
        (`skillpoint.robot.Robot.select_cameras`); the selection it had is restored after.

        Raises:
            CheckpointError: the checkpoint was trained at another policy-camera size than the robot's
                cameras give (checked before the first action).
            PolicyError: the policy output a NaN or Inf; that action is not sent to the robot.
        """
        spec = get_skill_spec(self.name)
        policy = self.policy
        policy.reset()
        latest = robot.policy_observation()
        self._check_cameras(policy, latest)
        start = latest["ee_pose"].astype(np.float64)

        def actions() -> Iterator[np.ndarray]:
            for i in range(spec.steps):
                action = np.asarray(policy.select_action(policy_frame(latest, start)), dtype=np.float32)
                # the next step renders (or reads) only the cameras the policy's next call uses
                robot.select_cameras(cameras_for_next_step(policy) if i + 1 < spec.steps else ())
                if not np.isfinite(action).all():
                    raise PolicyError(
                        f"the {self.name} policy ({self.checkpoint}) output the non-finite action "
                        f"{action.tolist()} at step {i + 1} of {spec.steps}; it was not sent to the robot. "
                        "Its weights or normalisation statistics hold a NaN or Inf (e.g. a diverged "
                        "training: look for a NaN loss in its metrics.jsonl); retrain it"
                    )
                yield np.clip(action, -1.0, 1.0)

        def observed(step: dict[str, Any]) -> None:
            nonlocal latest
            latest = step["obs"]
            if on_step is not None:
                on_step(step)

        previous = robot.select_cameras(cameras_for_next_step(policy))
        try:
            return execute(robot, actions(), observed)
        finally:
            robot.select_cameras(previous)

    def _check_cameras(self, policy: Any, obs: dict[str, Any]) -> None:
        """Refuse a checkpoint trained at another image size than the robot's policy cameras give.

        The size is the policy's ``config.image_shape`` (H, W); a policy without one is not checked.
        """
        config = getattr(policy, "config", None)
        shape = tuple(getattr(config, "image_shape", None) or ())
        for key in getattr(config, "image_keys", CAMERA_KEYS) if shape else ():
            got = tuple(np.shape(obs[key])[:2])
            if got != shape:
                (h, w), (gh, gw) = shape, got
                raise CheckpointError(
                    f"the {self.name} checkpoint {self.checkpoint} was trained on {w}x{h} camera images, "
                    f"but the robot's {key} camera gives {gw}x{gh}; render the policy cameras at {w}x{h} "
                    f"(EnvConfig.policy_size; `skillpoint run` and the benches take the size from the pick "
                    f"checkpoint, so every skill's checkpoint must share it), or retrain this skill on "
                    f"{gw}-px demonstrations (skillpoint collect --image-size {gw})"
                )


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
