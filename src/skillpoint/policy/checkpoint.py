"""Policy checkpoints: a directory with ``model.safetensors`` and ``config.json``, loadable with nothing else.

``config.json`` holds the format and version, the resolved `DiffusionPolicyConfig`, the normaliser
statistics, what the frozen image trunk is (``trunk``: encoder, weights' package and file hash,
input size, layer; null for the trained ResNet) and, for the ``dino`` encoder, the transformers
config of its backbone (whose frozen weights are in ``model.safetensors``, so no download or cache
is needed at load time). A pretrained trunk from a package (EfficientNet-Lite0, the packaged DINOv2)
is not copied: it loads from the installed package, and a checkpoint whose recorded ``trunk``
differs from what is installed is refused. Anything else the
writer wants to keep (the training config, the step, the data it was trained on) goes under
``"extra"``. Both files are written to temporary names first and renamed, so a crash never leaves a
half-written checkpoint under the real names.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from skillpoint.checkpoint_files import CONFIG_NAME, WEIGHTS_NAME, write_checkpoint_files
from skillpoint.errors import CheckpointError, MissingExtraError, SkillpointError
from skillpoint.policy.config import DiffusionPolicyConfig
from skillpoint.policy.diffusion import DiffusionPolicy

CHECKPOINT_FORMAT = "skillpoint.diffusion_policy"
CHECKPOINT_VERSION = 1


def save_policy(
    policy: DiffusionPolicy, directory: str | Path, extra: Mapping[str, Any] | None = None
) -> Path:
    """Write a checkpoint of ``policy``.

    Args:
        policy: the policy (write the EMA copy during training).
        directory: created if needed; existing checkpoint files in it are replaced.
        extra: JSON-ready data stored under ``"extra"`` in config.json.

    Returns:
        The directory.
    """
    tensors = {k: v.detach().cpu().contiguous() for k, v in policy.checkpoint_state_dict().items()}
    meta = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "policy": policy.config.to_dict(),
        "normalizer": policy.normalizer.to_dict(),
        "hf_encoder_config": policy.hf_encoder_config,
        "trunk": policy.trunk_identity,
        "extra": dict(extra or {}),
    }
    return write_checkpoint_files(directory, tensors, meta, CHECKPOINT_FORMAT, json_default=_json_default)


def _json_default(value: Any) -> Any:
    """Make transformers config values JSON-ready (they may hold tuples, paths or torch dtypes)."""
    if isinstance(value, tuple | set):
        return list(value)
    return str(value)


def read_checkpoint_config(directory: str | Path) -> dict[str, Any]:
    """The parsed, checked ``config.json`` of a checkpoint.

    Raises:
        CheckpointError: missing files, unreadable JSON, or another format or version.
    """
    directory = Path(directory)
    config_path, weights_path = directory / CONFIG_NAME, directory / WEIGHTS_NAME
    if not directory.is_dir() or not config_path.is_file() or not weights_path.is_file():
        raise CheckpointError(
            f"no policy checkpoint at {directory} (expected {WEIGHTS_NAME} and {CONFIG_NAME}); "
            "train one with: skillpoint train --data <store.zarr> --out <dir>"
        )
    try:
        meta = json.loads(config_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{config_path} is not valid JSON ({exc}); the checkpoint is corrupt") from exc
    if not isinstance(meta, dict) or meta.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{config_path} is not a skillpoint policy checkpoint config")
    if meta.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{directory} is checkpoint version {meta.get('version')}; this skillpoint reads "
            f"version {CHECKPOINT_VERSION}. Retrain with this version"
        )
    for key in ("policy", "normalizer"):
        if not isinstance(meta.get(key), dict):
            raise CheckpointError(f"{config_path} lacks {key!r}; the checkpoint is corrupt")
    return meta


def load_policy(directory: str | Path, device: str | torch.device = "cpu") -> DiffusionPolicy:
    """Load a checkpoint directory (or a training output directory, whose top level holds the latest one).

    Args:
        directory: holds ``model.safetensors`` and ``config.json``.
        device: where to put the weights.

    Returns:
        The policy in eval mode, with empty queues.

    Raises:
        CheckpointError: a missing or corrupt file, or weights that do not match the config.
    """
    directory = Path(directory)
    meta = read_checkpoint_config(directory)
    try:
        config = DiffusionPolicyConfig.from_dict(meta["policy"])
        # Building the module draws initial weights (overwritten below) from torch's RNG; keep the
        # caller's RNG untouched, so a seeded episode samples the same whether or not it loads a policy.
        with torch.random.fork_rng(devices=[]):
            policy = DiffusionPolicy(
                config, meta["normalizer"], hf_encoder_config=meta.get("hf_encoder_config")
            )
    except MissingExtraError:
        raise
    except (SkillpointError, TypeError, ValueError, KeyError) as exc:
        raise CheckpointError(f"{directory / CONFIG_NAME} holds an invalid policy config: {exc}") from exc
    try:
        tensors = load_file(str(directory / WEIGHTS_NAME))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(
            f"{directory / WEIGHTS_NAME} cannot be read ({exc}); the checkpoint is corrupt"
        ) from exc
    # a packaged trunk's weights come from the installed package: they must be the ones it trained on
    saved_trunk = meta.get("trunk")
    trunk = policy.trunk_identity if policy.packaged_trunk else None
    if saved_trunk is not None and trunk is not None and saved_trunk != trunk:
        raise CheckpointError(
            f"{directory} was trained on the frozen image trunk {saved_trunk}, but this installation "
            f"builds {trunk}; install the package version it names, or retrain"
        )
    expected = policy.checkpoint_state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    wrong = sorted(k for k in set(expected) & set(tensors) if expected[k].shape != tensors[k].shape)
    if missing or unexpected or wrong:
        raise CheckpointError(
            f"{directory / WEIGHTS_NAME} does not match its config: "
            f"missing {missing[:5]}, unexpected {unexpected[:5]}, wrong shape {wrong[:5]}"
            f"{' (and more)' if max(len(missing), len(unexpected), len(wrong)) > 5 else ''}"
        )
    policy.load_state_dict(tensors, strict=not policy.packaged_trunk)  # a packaged trunk has its weights
    return policy.to(device).eval()
