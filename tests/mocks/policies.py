"""Policy fakes for the failure tests: a policy that turns NaN, and a toy store to train a tiny one on.

`ScriptedPolicy` stands in for a loaded `skillpoint.policy.DiffusionPolicy` wherever a
`skillpoint.skills.learned.LearnedSkill` takes one (``LearnedSkill(..., _policy=fake)``, or a patched
``skillpoint.policy.load_policy``). `write_toy_store` writes a demonstration store with the keys the
learned skills feed (the cameras, ``ee_pose_rel``, ``gripper``, ``wrench``) in milliseconds, for the
``train_tiny`` fixture when what a test needs is a real checkpoint, not a good one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from skillpoint.data.store import DemoStore


@dataclass(frozen=True)
class FakePolicyConfig:
    """The part of `skillpoint.policy.DiffusionPolicyConfig` a skill reads: the camera size and keys."""

    image_shape: tuple[int, int]
    image_keys: tuple[str, ...] = ("wrist", "front", "side")


class ScriptedPolicy:
    """A policy whose n-th action (1-based, counted since `reset`) is ``action(n)``.

    Args:
        action: step number -> (5,) action; the default holds still with the gripper open.
        image_shape: (H, W) the policy claims it was trained at; None: it names no size (unchecked).

    Attributes:
        calls: `select_action` calls since the last `reset`.
        resets: `reset` calls.
    """

    def __init__(
        self,
        action: Callable[[int], np.ndarray] | None = None,
        image_shape: tuple[int, int] | None = None,
    ) -> None:
        self.action = action or (lambda n: np.array([0.0, 0.0, 0.0, 0.0, -1.0], np.float32))
        self.config = None if image_shape is None else FakePolicyConfig(image_shape)
        self.calls = 0
        self.resets = 0

    def reset(self) -> None:
        self.calls = 0
        self.resets += 1

    def select_action(self, obs: dict[str, Any]) -> np.ndarray:
        self.calls += 1
        return np.asarray(self.action(self.calls), np.float32)


def nan_from(step: int) -> Callable[[int], np.ndarray]:
    """An action function: still and open before ``step``, all NaN from it on."""

    def action(n: int) -> np.ndarray:
        if n >= step:
            return np.full(5, np.nan, np.float32)
        return np.array([0.0, 0.0, 0.0, 0.0, -1.0], np.float32)

    return action


def write_toy_store(path: str | Path, image_size: int = 32, steps: int = 12, seed: int = 0) -> DemoStore:
    """One random episode with the learned skills' keys (images ``image_size`` px), for `train_tiny`."""
    rng = np.random.default_rng(seed)
    cameras = ("wrist", "front", "side")
    store = DemoStore.create(
        path,
        task="gear-1",
        skill="pick",
        cameras={k: {"height": image_size, "width": image_size} for k in cameras},
        control_hz=10.0,
        config={"generator": "tests.mocks.policies.write_toy_store", "seed": seed},
    )
    writer = store.episode_writer(seed=seed)
    for _ in range(steps):
        image = rng.integers(0, 255, (image_size, image_size, 3), dtype=np.uint8)
        writer.add_step(
            **dict.fromkeys(cameras, image),
            ee_pose_rel=rng.normal(0, 0.01, 4),
            gripper=0.04,
            wrench=rng.normal(0, 0.1, 6),
            action=rng.uniform(-1, 1, 5).astype(np.float32),
        )
    writer.commit()
    return store
