"""Learned primitive skills: Diffusion Policy with a DiT denoiser, its checkpoints and its training.

The configs import eagerly (no torch); the model, checkpoint and training modules import torch and
diffusers and are loaded on first use::

    from skillpoint.policy import DiffusionPolicyConfig, TrainConfig, train_policy, load_policy

    ckpt = train_policy("data/pick.zarr", "ckpt/pick", TrainConfig(steps=500))
    policy = load_policy(ckpt)           # eval mode
    policy.reset()
    action = policy.select_action(obs)   # (5,) float32, re-plans every n_action_steps
"""

from __future__ import annotations

import importlib
from typing import Any

from skillpoint.policy.config import DiffusionPolicyConfig, TrainConfig

_LAZY = {
    "DiffusionPolicy": "skillpoint.policy.diffusion",
    "load_policy": "skillpoint.policy.checkpoint",
    "save_policy": "skillpoint.policy.checkpoint",
    "train_policy": "skillpoint.policy.train",
}

__all__ = [
    "DiffusionPolicy",
    "DiffusionPolicyConfig",
    "TrainConfig",
    "load_policy",
    "save_policy",
    "train_policy",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'skillpoint.policy' has no attribute {name!r}")
