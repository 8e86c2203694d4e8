"""The feature cache: a frozen trunk's feature maps of every stored frame, computed once, beside the data.

A frozen encoder gives the same features for the same image at every training step, so running it
500 steps x 64 samples x 3 cameras x 2 frames times is waste: `cached_features` runs it once per
stored frame and camera and keeps the result on disk. Training then reads the features
(`skillpoint.data.dataset.SequenceDataset` ``features=``) and never runs the image network;
inference runs the same trunk on the live images.

Layout, beside the demonstrations (``<data>.features/``, e.g. ``data/pick.zarr.features/``)::

    <data>.features/<key>/meta.json     what the entry is: the trunk identity, image shape, dataset
                                        digest, the feature shape, when and how long it took
    <data>.features/<key>/<camera>.npy  float16 (T, C, h, w): every stored frame of that camera

The ``key`` is a hash of the trunk's identity (encoder, weights' package and file hash, input size,
layer), the image shape and the dataset's digest (a hash of every stored image and of the episode
boundaries), so a changed trunk, weights, size or dataset (an appended episode, a re-recorded store)
is a new entry, never a stale one. An entry is written into a temporary directory and renamed into
place only when every file is complete, so a killed extraction never leaves an entry that reads as
complete; older entries of the same trunk for another dataset version are removed then.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from skillpoint.errors import DatasetError

CACHE_FORMAT = "skillpoint.features"
CACHE_VERSION = 1
FEATURES_SUFFIX = ".features"


@dataclass(frozen=True)
class CacheInfo:
    """Where a feature-cache entry is and how it was obtained.

    Attributes:
        path: the entry's directory.
        key: its key.
        hit: it was read from disk (False: computed now).
        seconds: time to read or compute it.
        frames: stored frames per camera.
    """

    path: Path
    key: str
    hit: bool
    seconds: float
    frames: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "path": str(self.path),
            "key": self.key,
            "hit": self.hit,
            "seconds": self.seconds,
            "frames": self.frames,
        }


def cache_root(data_path: str | Path) -> Path:
    """The cache directory beside a dataset: ``<data>.features``."""
    return Path(f"{Path(data_path)}{FEATURES_SUFFIX}")


def dataset_digest(images: Mapping[str, np.ndarray], episode_ends: np.ndarray) -> str:
    """A hash of the stored frames (every camera's bytes and shape) and the episode boundaries."""
    digest = hashlib.blake2b(digest_size=16)
    digest.update(np.ascontiguousarray(episode_ends, dtype=np.int64).tobytes())
    for key in sorted(images):
        array = np.ascontiguousarray(images[key])
        digest.update(f"{key}:{array.dtype}:{array.shape}".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def cache_key(identity: Mapping[str, Any], image_shape: Sequence[int], digest: str) -> str:
    """The entry key of (trunk identity, image shape, dataset digest)."""
    text = json.dumps(
        {"identity": dict(identity), "image_shape": list(image_shape), "data": digest, "v": CACHE_VERSION},
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:20]


@torch.no_grad()
def compute_features(trunk: nn.Module, images: np.ndarray, batch_size: int = 64) -> np.ndarray:
    """Run a frozen trunk over (T, H, W, 3) uint8 frames: (T, C, h, w) float16."""
    trunk.eval()
    device = next((p.device for p in trunk.parameters()), torch.device("cpu"))
    out = []
    for start in range(0, len(images), batch_size):
        chunk = torch.from_numpy(np.ascontiguousarray(images[start : start + batch_size])).to(device)
        out.append(trunk(chunk.permute(0, 3, 1, 2)).to(torch.float16).cpu().numpy())  # (b, C, h, w)
    return np.concatenate(out)


def _complete(entry: Path, cameras: Sequence[str], frames: int) -> dict[str, Any] | None:
    """The entry's meta when it is complete and consistent, else None."""
    try:
        meta = json.loads((entry / "meta.json").read_text())
    except (OSError, ValueError):
        return None
    if meta.get("format") != CACHE_FORMAT or meta.get("version") != CACHE_VERSION:
        return None
    if meta.get("frames") != frames or not all(c in meta.get("cameras", ()) for c in cameras):
        return None
    if not all((entry / f"{c}.npy").is_file() for c in cameras):
        return None
    return meta


def cached_features(
    data_path: str | Path,
    trunk: nn.Module,
    images: Mapping[str, np.ndarray],
    episode_ends: np.ndarray,
    batch_size: int = 64,
    echo: Callable[[str], None] | None = None,
) -> tuple[dict[str, np.ndarray], CacheInfo]:
    """Every stored frame's features under ``trunk``, from the cache beside the data or computed now.

    Args:
        data_path: the dataset (a zarr store or a LeRobot directory); the cache goes beside it.
        trunk: a frozen trunk with an ``identity`` (`skillpoint.policy.pretrained`).
        images: camera -> (T, H, W, 3) uint8, every stored frame in store order.
        episode_ends: (E,) the store's episode ends (part of the dataset's version).
        batch_size: frames per trunk call while computing.
        echo: progress messages.

    Returns:
        (camera -> (T, C, h, w) float16 features, where they came from).

    Raises:
        DatasetError: the cameras hold different numbers of frames, or the trunk has no identity.
    """
    identity = getattr(trunk, "identity", None)
    if identity is None:
        raise DatasetError("only a frozen trunk with an identity can have its features cached")
    cameras = sorted(images)
    frames = {len(images[c]) for c in cameras}
    if len(frames) != 1:
        raise DatasetError(f"cameras {cameras} hold different numbers of frames: {sorted(frames)}")
    (n_frames,) = frames
    tic = time.perf_counter()
    digest = dataset_digest(images, episode_ends)
    image_shape = images[cameras[0]].shape[1:3]
    key = cache_key(identity, image_shape, digest)
    root = cache_root(data_path)
    entry = root / key
    if _complete(entry, cameras, n_frames) is not None:
        try:
            features = {c: np.load(entry / f"{c}.npy") for c in cameras}
        except (OSError, ValueError):
            features = None
        if features is not None and all(f.shape[0] == n_frames for f in features.values()):
            return features, CacheInfo(entry, key, True, time.perf_counter() - tic, n_frames)
        shutil.rmtree(entry, ignore_errors=True)  # unreadable: compute it again
    if echo is not None:
        echo(f"features: {identity['encoder']} on {n_frames} frames x {len(cameras)} cameras -> {entry}")
    features = {c: compute_features(trunk, images[c], batch_size) for c in cameras}
    seconds = time.perf_counter() - tic
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / f".{key}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        for c in cameras:
            np.save(tmp / f"{c}.npy", features[c])
        meta = {
            "format": CACHE_FORMAT,
            "version": CACHE_VERSION,
            "identity": dict(identity),
            "image_shape": list(image_shape),
            "data": digest,
            "frames": n_frames,
            "cameras": cameras,
            "feature_shape": list(features[cameras[0]].shape[1:]),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "seconds": round(seconds, 3),
        }
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")  # last: the entry is whole
        try:
            os.rename(tmp, entry)
        except OSError:  # another process finished the same entry first: keep theirs
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _prune(root, identity, cameras, keep=entry)
    return features, CacheInfo(entry, key, False, seconds, n_frames)


def _prune(root: Path, identity: Mapping[str, Any], cameras: Sequence[str], keep: Path) -> None:
    """Remove entries of the same trunk and cameras for other versions of the dataset (never hit again).

    An entry of another camera subset (a wrist-only policy beside a three-camera one) is kept.
    """
    for other in root.iterdir():
        if other.name.startswith(".") and ".tmp-" in other.name:
            if not _alive(other.name.split(".tmp-")[1].split("-")[0]):
                shutil.rmtree(other, ignore_errors=True)  # left by a killed extraction
            continue
        if other == keep:
            continue
        try:
            meta = json.loads((other / "meta.json").read_text())
        except (OSError, ValueError):
            continue
        if meta.get("identity") == dict(identity) and meta.get("cameras") == list(cameras):
            shutil.rmtree(other, ignore_errors=True)


def _alive(pid: str) -> bool:
    """Whether a process with this id runs (an unparseable id counts as alive: leave its files)."""
    try:
        os.kill(int(pid), 0)
    except ValueError:
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
