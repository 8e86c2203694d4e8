"""Synthetic demonstrations and tiny policy configs for the policy tests (CPU, seconds)."""

import numpy as np
import pytest

from skillpoint.data.store import DemoStore
from skillpoint.policy.config import DiffusionPolicyConfig, TrainConfig

IMAGE = 32


def tiny_policy_config(**overrides) -> DiffusionPolicyConfig:
    kw = dict(
        lowdim_keys=("ee_pose", "gripper", "wrench"),  # what the synthetic store below writes
        lowdim_dims=(4, 1, 6),
        image_shape=(IMAGE, IMAGE),
        encoder="resnet18",  # the trained trunk; tests of the frozen ones name theirs
        crop_ratio=0.875,
        resnet_width=8,
        num_keypoints=4,
        d_model=32,
        n_layers=1,
        n_heads=2,
        horizon=8,
        n_action_steps=4,
        dropout=0.0,
        num_inference_steps=5,
    )
    kw.update(overrides)
    return DiffusionPolicyConfig(**kw)


def tiny_train_config(**overrides) -> TrainConfig:
    kw = dict(
        policy=tiny_policy_config(),
        steps=2,
        batch_size=4,
        save_every=2,
        log_every=1,
        device="cpu",
        num_threads=1,
    )
    kw.update(overrides)
    return TrainConfig(**kw)


def write_reaching_store(path, n_episodes: int = 3, length: int = 12, seed: int = 0) -> DemoStore:
    """A toy visual-servoing task: a bright square marks a target, the action steps towards it.

    Each camera shows the target as a white square on a dark image; the action's first two dims point
    from the end effector to the target (clipped to [-1, 1]), so the images carry what the actions need.
    """
    rng = np.random.default_rng(seed)
    store = DemoStore.create(
        path,
        task="toy",
        skill="pick",
        cameras={k: {"height": IMAGE, "width": IMAGE} for k in ("wrist", "front", "side")},
        control_hz=10.0,
        config={"generator": "write_reaching_store", "seed": seed},
    )
    for e in range(n_episodes):
        target = rng.uniform(0.2, 0.8, 2)
        pos = rng.uniform(0.2, 0.8, 2)
        writer = store.episode_writer(seed=seed + e)
        for _ in range(length):
            image = np.zeros((IMAGE, IMAGE, 3), np.uint8)
            r, c = (target * (IMAGE - 4)).astype(int)
            image[r : r + 4, c : c + 4] = 255
            action = np.zeros(5, np.float32)
            action[:2] = np.clip(5.0 * (target - pos), -1, 1)
            action[4] = 1.0 if np.linalg.norm(target - pos) < 0.05 else -1.0
            writer.add_step(
                wrist=image,
                front=image,
                side=image,
                ee_pose=np.array([*pos, 0.1, 0.0]),
                gripper=0.04,
                wrench=rng.normal(0, 0.1, 6),
                action=action,
            )
            pos = pos + 0.1 * action[:2]
        writer.commit()
    return store


@pytest.fixture
def reaching_store(tmp_path):
    return write_reaching_store(tmp_path / "reach.zarr")


def stats_of(store: DemoStore, keys=("ee_pose", "gripper", "wrench", "action")) -> dict:
    return {k: {"min": store.read(k).min(0), "max": store.read(k).max(0)} for k in keys}


def obs_batch(store: DemoStore, n_obs_steps: int = 2, batch: int = 2) -> dict:
    """The first frames of the store as a (B, T, ...) observation batch."""
    import torch

    out = {}
    for key in ("wrist", "front", "side"):
        frames = torch.from_numpy(store.read(key)[: batch * n_obs_steps]).permute(
            0, 3, 1, 2
        )  # (B*T, 3, H, W)
        out[key] = frames.reshape(batch, n_obs_steps, *frames.shape[1:])
    for key in ("ee_pose", "gripper", "wrench"):
        values = torch.from_numpy(store.read(key)[: batch * n_obs_steps])
        out[key] = values.reshape(batch, n_obs_steps, -1)
    return out


# Test modules cannot import from conftest under --import-mode=importlib, so the helpers are fixtures.


@pytest.fixture
def policy_config():
    return tiny_policy_config


@pytest.fixture
def train_config():
    return tiny_train_config


@pytest.fixture
def make_store():
    return write_reaching_store


@pytest.fixture
def store_stats():
    return stats_of


@pytest.fixture
def make_obs():
    return obs_batch
