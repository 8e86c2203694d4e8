"""The monolithic baseline: one Diffusion Policy for the whole assembly, run from reset.

Same architecture, inputs and training budget as a primitive's policy, but trained on whole-task
demonstrations (``skillpoint collect --skill task``) and executed without any VLM: it must find, pick
and insert every gear by itself.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skillpoint.control import drive
from skillpoint.policy.view import cameras_for_next_step, policy_frame
from skillpoint.sim.env import GearAssemblyEnv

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
        latest = env.policy_observation()
        start = latest["ee_pose"].astype(np.float64)
        done = False

        def actions() -> Iterator[np.ndarray]:
            while not done:
                action = np.clip(policy.select_action(policy_frame(latest, start)), -1.0, 1.0)
                env.select_cameras(cameras_for_next_step(policy))  # render what the next call reads
                yield action

        def observed(step: dict[str, Any]) -> None:
            nonlocal latest, done
            latest, done = step["obs"], bool(step["info"]["is_success"])

        previous = env.select_cameras(cameras_for_next_step(policy))
        try:
            steps = drive(env, actions(), observed, max_steps=self.max_steps)
        finally:
            env.select_cameras(previous)
        info = env.task_info()
        parts = {g["label"]: bool(g["seated"]) for g in info["gears"].values()}
        return bool(info["is_success"]), parts, steps
