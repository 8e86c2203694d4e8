"""The monolithic baseline: one Diffusion Policy for the whole assembly, run from reset.

Same architecture, inputs and training budget as a primitive's policy, but trained on whole-task
demonstrations (``skillpoint collect --skill task``) and executed without any VLM: it must find, pick
and insert every gear by itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skillpoint.sim.env import GearAssemblyEnv
from skillpoint.skills.learned import with_relative_pose

MONOLITHIC_MAX_STEPS = 450
"""Control steps a monolithic episode may take: about twice the expert's ~220 for three gears."""


@dataclass
class MonolithicPolicy:
    """A whole-task policy checkpoint and how long it may run."""

    checkpoint: Path
    max_steps: int = MONOLITHIC_MAX_STEPS
    _policy: Any = field(default=None, repr=False)

    @property
    def policy(self) -> Any:
        """The loaded policy (loaded on first use)."""
        if self._policy is None:
            from skillpoint.policy import load_policy

            self._policy = load_policy(self.checkpoint)
        return self._policy

    def run(self, env: GearAssemblyEnv) -> tuple[bool, dict[str, bool], int]:
        """Run from the env's current (reset) state until success or ``max_steps``.

        Returns:
            (task success, part label -> seated, steps taken).
        """
        policy = self.policy
        policy.reset()
        obs = env.policy_observation()
        start = obs["ee_pose"].astype(np.float64)
        info = env.task_info()
        steps = 0
        for steps in range(1, self.max_steps + 1):  # noqa: B007  (steps is reported)
            action = np.clip(policy.select_action(with_relative_pose(obs, start)), -1.0, 1.0)
            obs, _, terminated, _, info = env.step(action)
            if terminated:
                break
        parts = {g["label"]: bool(g["seated"]) for g in info["gears"].values()}
        return bool(info["is_success"]), parts, steps
