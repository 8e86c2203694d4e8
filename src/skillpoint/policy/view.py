"""What a skill's policy sees: one definition for recording demonstrations and for running them.

A demonstration step (`skillpoint.data.collect`) and the observation a `LearnedSkill` or the
monolithic baseline hands to ``select_action`` are both built by `policy_frame`, so training and
serving cannot drift apart: the cameras, the absolute pose, the pose relative to the skill's first
pose (``ee_pose_rel``, yaw wrapped to [-pi, pi)), the finger opening and the wrist wrench. A
checkpoint records the image size it was trained at (`checkpoint_image_size`); the env's policy
cameras must render at that size.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from skillpoint.data.store import ACTION_KEY, IMAGE_KEYS
from skillpoint.errors import CheckpointError

CAMERA_KEYS: tuple[str, ...] = IMAGE_KEYS
"""The policy cameras, in the order they are stored and encoded."""
STATE_KEYS: tuple[str, ...] = ("ee_pose", "ee_pose_rel", "gripper", "wrench")
"""The low-dimensional inputs a demonstration step stores (the default policy reads all four)."""

__all__ = [
    "ACTION_KEY",
    "CAMERA_KEYS",
    "STATE_KEYS",
    "cameras_for_next_step",
    "checkpoint_image_size",
    "policy_frame",
    "relative_pose",
]


def relative_pose(pose: np.ndarray, start_pose: np.ndarray) -> np.ndarray:
    """(4,) float32 ``pose - start_pose`` with the yaw difference wrapped to [-pi, pi)."""
    rel = np.asarray(pose, np.float64) - np.asarray(start_pose, np.float64)
    rel[3] = (rel[3] + math.pi) % (2 * math.pi) - math.pi
    return rel.astype(np.float32)


def policy_frame(obs: Mapping[str, np.ndarray], start_pose: np.ndarray) -> dict[str, np.ndarray]:
    """One step as the policy sees it (and as a demonstration stores it).

    Args:
        obs: the env's observation (`skillpoint.robot.Robot.policy_observation`): the cameras,
            ``ee_pose``, ``gripper``, ``wrench``. A camera it lacks (not selected for this step,
            `cameras_for_next_step`) is left out of the frame too.
        start_pose: (4,) the pose at the skill's first step.

    Returns:
        The cameras, ``ee_pose``, ``ee_pose_rel``, ``gripper`` and ``wrench``.
    """
    frame = {k: obs[k] for k in (*(c for c in CAMERA_KEYS if c in obs), "ee_pose", "gripper", "wrench")}
    frame["ee_pose_rel"] = relative_pose(obs["ee_pose"], start_pose)
    return frame


def cameras_for_next_step(policy: Any) -> tuple[str, ...] | None:
    """The cameras ``policy`` reads from the next step's observation, for `Robot.select_cameras`.

    Its image keys when the next ``select_action`` call feeds a prediction, none when it does not
    (a Diffusion Policy re-plans every ``n_action_steps`` steps from its last ``n_obs_steps``
    observations); None (every camera) for a policy that does not say
    (no ``images_needed_next``).
    """
    needed = getattr(policy, "images_needed_next", None)
    if needed is None:
        return None
    return tuple(getattr(policy.config, "image_keys", CAMERA_KEYS)) if needed() else ()


def checkpoint_image_size(directory: str | Path) -> int:
    """The square policy-camera size a checkpoint was trained at, read from its ``config.json``.

    Raises:
        CheckpointError: no readable checkpoint config, or no image size in it.
    """
    path = Path(directory) / "config.json"
    try:
        shape = json.loads(path.read_text())["policy"]["image_shape"]
        return int(shape[0])
    except FileNotFoundError:
        raise CheckpointError(
            f"no policy checkpoint at {directory} (expected config.json and model.safetensors); "
            "train one with: skillpoint train --data <store.zarr> --out <dir>"
        ) from None
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise CheckpointError(
            f"{path} holds no readable policy image size ({exc}); the checkpoint is corrupt"
        ) from exc
