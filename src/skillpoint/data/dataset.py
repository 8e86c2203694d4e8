"""Training sequences from a demonstration store, sampled like Diffusion Policy's ``SequenceSampler``.

One sample is a window of ``horizon`` consecutive steps of one episode. Its first ``n_obs_steps``
frames are the observation, all ``horizon`` actions the target. Windows may start up to
``n_obs_steps - 1`` steps before the episode and end up to ``n_action_steps - 1`` steps after it;
those frames repeat the first / last frame. So every step from the first to the one with
``n_action_steps`` actions left is a "current" step, and the executed part of a target
(``[n_obs_steps - 1, n_obs_steps - 1 + n_action_steps)``) never holds padding.

The whole store is read into memory once (10 demonstrations of 3 cameras at 96x96 are ~100-200 MB),
images transposed to channels-first uint8; `get_batch` gathers a batch with one index operation.

Demonstrations come from a `DemoSource`: a zarr `DemoStore`, or a local LeRobotDataset v3.0 named
``lerobot:DIR`` (`skillpoint.data.lerobot`); `open_demos` opens either from its name.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from skillpoint.data.store import ACTION_KEY, DemoStore
from skillpoint.errors import ConfigError, DatasetError

LEROBOT_PREFIX = "lerobot:"
"""Data named ``lerobot:DIR`` is a local LeRobotDataset v3.0 directory; anything else a zarr store."""


class DemoSource(Protocol):
    """Demonstrations as training reads them: per-step arrays of all episodes, concatenated in time.

    `DemoStore` is one; `skillpoint.data.lerobot.LeRobotSource` (a LeRobot dataset through a key map)
    is another.
    """

    path: Path

    @property
    def keys(self) -> tuple[str, ...]:
        """The per-step keys it has."""
        ...

    @property
    def n_episodes(self) -> int:
        """Number of episodes."""
        ...

    @property
    def n_steps(self) -> int:
        """Number of steps over all episodes."""
        ...

    @property
    def episode_ends(self) -> np.ndarray:
        """(E,) int64 cumulative episode ends."""
        ...

    @property
    def skill(self) -> str:
        """What was demonstrated (a progress-bar label)."""
        ...

    @property
    def control_hz(self) -> float:
        """Control rate of the steps, Hz."""
        ...

    def shape(self, key: str) -> tuple[int, ...]:
        """Per-step shape of a key."""
        ...

    def read(self, key: str) -> np.ndarray:
        """Every step of one key, in memory: (n_steps, ...)."""
        ...


def open_demos(
    data: str | Path, key_map: Mapping[str, str] | None = None, keys: Sequence[str] = ()
) -> DemoSource:
    """Open demonstrations by name: a zarr store path, or ``lerobot:DIR`` for a local LeRobot dataset.

    Args:
        data: the store path, or ``lerobot:`` followed by the LeRobot dataset's directory.
        key_map: for ``lerobot:DIR`` only, ``{LeRobot key: skillpoint key}`` (see `skillpoint.data.lerobot`;
            not needed for a dataset skillpoint exported).
        keys: keys the caller will read; a LeRobot dataset with nothing for one of them is refused here,
            with its LeRobot keys in the message.

    Raises:
        DatasetError: no such store or dataset, or (LeRobot) a key with no source.
        ConfigError: a key map for a zarr store, or a malformed one.
    """
    text = str(data)
    if text.startswith(LEROBOT_PREFIX):
        from skillpoint.data.lerobot import open_lerobot  # pyarrow and av: the lerobot extra

        return open_lerobot(text[len(LEROBOT_PREFIX) :], key_map, required=keys)
    if key_map:
        raise ConfigError(
            f"a key map applies to lerobot:DIR data; {text} is a zarr store, whose keys are ours"
        )
    return DemoStore.open(data)


def split_episodes(n_episodes: int, val_fraction: float, seed: int = 0) -> tuple[list[int], list[int]]:
    """Split episode indices into train and validation sets.

    Args:
        n_episodes: how many episodes the store has.
        val_fraction: fraction held out, in [0, 1); at least one episode is held out when > 0, and at
            least one is always kept for training.
        seed: seed of the shuffle.

    Returns:
        (train, val) sorted episode indices.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    if n_episodes < 1:
        raise DatasetError("the store has no finished episode; record some with skillpoint collect")
    n_val = 0 if val_fraction == 0 else min(n_episodes - 1, max(1, round(val_fraction * n_episodes)))
    order = np.random.default_rng(seed).permutation(n_episodes)
    return sorted(order[n_val:].tolist()), sorted(order[:n_val].tolist())


class SequenceDataset(torch.utils.data.Dataset):
    """Windows of observations and actions from demonstrations.

    An item (and, with a leading batch axis, a batch) is a dict:

    - each image key: uint8 (n_obs_steps, 3, H, W), RGB channels first; or, for a camera whose
      frozen-trunk features were given (``features``), ``features.<camera>``: float16
      (n_obs_steps, C, h, w) instead;
    - each low-dim key: float32 (n_obs_steps, D);
    - ``action``: float32 (horizon, A), raw (the policy normalises).

    Args:
        store: an open `DemoSource` or its name (`open_demos`).
        image_keys: cameras to read.
        lowdim_keys: low-dimensional observation keys to read.
        n_obs_steps: observation frames per sample.
        horizon: actions per sample.
        n_action_steps: actions executed per chunk; sets how far past an episode's end a window may reach.
        episodes: episode indices to sample from (all when None), e.g. a train/val split.
        features: camera -> (n_steps, C, h, w) precomputed feature maps of every stored frame
            (`skillpoint.policy.features.cached_features`); those cameras' images are not loaded.
    """

    def __init__(
        self,
        store: DemoSource | str | Path,
        image_keys: Sequence[str],
        lowdim_keys: Sequence[str],
        n_obs_steps: int = 2,
        horizon: int = 16,
        n_action_steps: int = 8,
        episodes: Sequence[int] | None = None,
        features: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        store = open_demos(store) if isinstance(store, (str, Path)) else store
        if store.n_episodes == 0:
            raise DatasetError(f"{store.path} has no finished episode; record some with skillpoint collect")
        missing = [k for k in (*image_keys, *lowdim_keys, ACTION_KEY) if k not in store.keys]
        if missing:
            raise DatasetError(f"{store.path} lacks keys {missing}; it has {list(store.keys)}")
        if not 1 <= n_obs_steps <= horizon or not 1 <= n_action_steps <= horizon - n_obs_steps + 1:
            raise ValueError(
                f"need 1 <= n_obs_steps <= horizon and 1 <= n_action_steps <= horizon - n_obs_steps + 1; got "
                f"n_obs_steps={n_obs_steps}, horizon={horizon}, n_action_steps={n_action_steps}"
            )
        self.image_keys = tuple(image_keys)
        self.lowdim_keys = tuple(lowdim_keys)
        self.n_obs_steps = n_obs_steps
        self.horizon = horizon
        self.episodes = (
            list(range(store.n_episodes)) if episodes is None else sorted(int(e) for e in episodes)
        )
        if not self.episodes or not all(0 <= e < store.n_episodes for e in self.episodes):
            raise DatasetError(f"episodes must be a non-empty subset of 0..{store.n_episodes - 1}")

        # Windows: frame indices (N, horizon) into the concatenated arrays, edges clipped (= repeated).
        ends = store.episode_ends
        starts = np.concatenate([[0], ends[:-1]])
        pad_before, pad_after = n_obs_steps - 1, n_action_steps - 1
        windows = []
        for e in self.episodes:
            first, length = int(starts[e]), int(ends[e] - starts[e])
            offsets = np.arange(-pad_before, length - horizon + pad_after + 1)  # window start per sample
            if offsets.size == 0:
                continue
            rel = np.clip(offsets[:, None] + np.arange(horizon)[None, :], 0, length - 1)  # (n, horizon)
            windows.append(first + rel)
        if not windows:
            raise DatasetError(
                f"every selected episode is shorter than horizon - n_action_steps + 1 = "
                f"{horizon - n_action_steps + 1} steps; record longer episodes or shorten the horizon"
            )
        # Only the frames of the selected episodes are kept in memory; windows index into those.
        keep = np.concatenate([np.arange(starts[e], ends[e]) for e in self.episodes])
        remap = np.full(int(ends[-1]), -1, dtype=np.int64)
        remap[keep] = np.arange(keep.size)
        self.windows = torch.from_numpy(remap[np.concatenate(windows)])  # (N, horizon) int64
        features = dict(features or {})
        for k, f in features.items():
            if f.shape[0] != store.n_steps:
                raise DatasetError(f"features of {k!r} hold {f.shape[0]} frames, the store {store.n_steps}")
        self.features = {
            f"features.{k}": torch.from_numpy(np.ascontiguousarray(features[k][keep]))  # (T, C, h, w)
            for k in self.image_keys
            if k in features
        }
        self.images = {
            k: torch.from_numpy(
                np.ascontiguousarray(store.read(k)[keep].transpose(0, 3, 1, 2))
            )  # (T, 3, H, W)
            for k in self.image_keys
            if k not in features
        }
        self.lowdim = {k: torch.from_numpy(store.read(k)[keep].astype(np.float32)) for k in self.lowdim_keys}
        self.action = torch.from_numpy(store.read(ACTION_KEY)[keep].astype(np.float32))  # (T, A)
        self.control_hz = store.control_hz

    def __len__(self) -> int:
        return self.windows.shape[0]

    def get_batch(self, indices: torch.Tensor | Sequence[int]) -> dict[str, torch.Tensor]:
        """A batch of samples: the item layout with a leading batch axis B."""
        idx = torch.as_tensor(indices, dtype=torch.long)
        frames = self.windows[idx]  # (B, horizon)
        obs = frames[:, : self.n_obs_steps]  # (B, n_obs)
        batch = {k: v[obs] for k, v in self.images.items()}  # (B, n_obs, 3, H, W)
        batch.update({k: v[obs] for k, v in self.features.items()})  # (B, n_obs, C, h, w)
        batch.update({k: v[obs] for k, v in self.lowdim.items()})  # (B, n_obs, D)
        batch[ACTION_KEY] = self.action[frames]  # (B, horizon, A)
        return batch

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if not -len(self) <= index < len(self):
            raise IndexError(f"sample {index} out of range; the dataset has {len(self)}")
        return {k: v[0] for k, v in self.get_batch([index % len(self)]).items()}

    def frame_stats(self) -> dict[str, dict[str, np.ndarray]]:
        """Per-dimension min and max over every kept frame of each low-dim key and ``action``."""
        arrays = {**self.lowdim, ACTION_KEY: self.action}
        return {
            k: {"min": v.min(dim=0).values.numpy(), "max": v.max(dim=0).values.numpy()}
            for k, v in arrays.items()
        }
