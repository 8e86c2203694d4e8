"""The demonstration store: one zarr v3 store per dataset, in the Diffusion Policy layout.

Layout (``T`` is the total number of control steps over all episodes)::

    <path>.zarr/
      zarr.json               attributes: format, version, task, skill, cameras, control_hz, config
      data/<key>              one array per per-step key, episodes concatenated along axis 0
        wrist, front, side    uint8   (T, H, W, 3) RGB, chunked ~100 frames
        ee_pose               float32 (T, 4)  x, y, z in m, yaw in rad
        gripper               float32 (T, 1)  finger opening in m
        wrench                float32 (T, 6)  force in N, torque in N m
        action                float32 (T, 5)  dx, dy, dz, dyaw, gripper, each in [-1, 1]
        ...                   other keys (e.g. ee_pose_rel) are stored as given
      meta/episode_ends       int64 (E,) cumulative: episode i is data[ends[i-1]:ends[i]]
      meta/episode_seeds      int64 (E,) the seed each episode was recorded with

Writing is crash-safe by ordering: an episode is buffered in memory, then every ``data/`` array is
appended, then ``meta/episode_seeds``, and ``meta/episode_ends`` last. ``episode_ends`` is therefore
the commit record: frames past ``episode_ends[-1]`` belong to a half-written episode. Opening with
``mode="a"`` truncates them (so an interrupted collection resumes and loses no finished episode);
opening read-only ignores them.

This module needs numpy and zarr only (no torch, no simulator), so the collection code can import it.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import zarr

from skillpoint.errors import DatasetError

STORE_FORMAT = "skillpoint.demos"
STORE_VERSION = 1
IMAGE_CHUNK_FRAMES = 100
"""Frames per chunk of an image array: ~2.8 MB per chunk at 96x96, a few chunks per episode."""
LOWDIM_CHUNK_FRAMES = 2048
"""Frames per chunk of a low-dimensional array."""
ACTION_LIMIT = 1.0 + 1e-5
"""Actions are already normalised to [-1, 1] by the env's action space; anything outside is a bug."""


@dataclass(frozen=True)
class KeySpec:
    """The dtype and per-step shape a known key must have.

    Attributes:
        dtype: numpy dtype name.
        shape: per-step shape (without the time axis).
        description: what the values are, with units.
    """

    dtype: str
    shape: tuple[int, ...]
    description: str


LOWDIM_KEYS: dict[str, KeySpec] = {
    "ee_pose": KeySpec("float32", (4,), "end-effector x, y, z in m and yaw in rad"),
    "gripper": KeySpec("float32", (1,), "finger opening in m"),
    "wrench": KeySpec("float32", (6,), "wrist force in N and torque in N m"),
    "action": KeySpec("float32", (5,), "dx, dy, dz, dyaw, gripper, each normalised to [-1, 1]"),
}
"""The per-step low-dimensional keys the simulator writes; their dtype and shape are checked."""
IMAGE_KEYS: tuple[str, ...] = ("wrist", "front", "side")
"""The camera names the simulator writes; every camera of a store is stored as uint8 (T, H, W, 3)."""
ACTION_KEY = "action"


def _json_ready(value: Any, what: str) -> Any:
    """Round-trip a value through JSON so attributes hold exactly what will be read back."""
    try:
        return json.loads(json.dumps(value))
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{what} must be JSON-serialisable: {exc}") from exc


class DemoStore:
    """A demonstration store on disk. Make one with `create`, `open` or `open_or_create`.

    Attributes:
        path: the store's directory.
        writable: opened for appending.
        truncated_frames: frames of a half-written episode dropped when the store was opened
            (``mode="a"``) or ignored (``mode="r"``).
    """

    def __init__(self, group: zarr.Group, path: Path, writable: bool) -> None:
        self._group = group
        self.path = path
        self.writable = writable
        self.truncated_frames = 0
        self._check_format()
        self._n_frames = 0
        self._ends = np.zeros(0, dtype=np.int64)
        self._seeds = np.zeros(0, dtype=np.int64)
        self._recover()

    # ---- opening ---------------------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        path: str | Path,
        *,
        task: str,
        skill: str,
        cameras: Mapping[str, Mapping[str, Any]],
        control_hz: float,
        config: Mapping[str, Any] | None = None,
        overwrite: bool = False,
    ) -> DemoStore:
        """Create an empty store.

        Args:
            path: the store directory (conventionally ``*.zarr``).
            task: the task the demonstrations belong to (e.g. ``"gear_assembly"``).
            skill: the primitive recorded (``pick``, ``place``, ``insert``) or ``task`` for whole runs.
            cameras: camera name -> JSON-ready description (e.g. `CameraModel.to_dict()`); when it
                holds ``height`` and ``width`` the image arrays must have that size.
            control_hz: control rate of the recorded steps, Hz.
            config: the resolved collection config, stored as JSON.
            overwrite: replace an existing store at ``path``.

        Raises:
            DatasetError: the path exists (and ``overwrite`` is false) or an argument is invalid.
        """
        path = Path(path)
        if path.exists():
            if not overwrite:
                raise DatasetError(
                    f"{path} already exists; open it with DemoStore.open(..., mode='a') to append, "
                    "or pass overwrite=True to replace it"
                )
            shutil.rmtree(path)
        if not cameras:
            raise DatasetError("a store needs at least one camera")
        if not (control_hz > 0 and math.isfinite(control_hz)):
            raise DatasetError(f"control_hz must be a positive number, got {control_hz}")
        attrs = {
            "format": STORE_FORMAT,
            "version": STORE_VERSION,
            "task": str(task),
            "skill": str(skill),
            "cameras": _json_ready({str(k): dict(v) for k, v in cameras.items()}, "cameras"),
            "control_hz": float(control_hz),
            "config": _json_ready(dict(config or {}), "config"),
        }
        group = zarr.open_group(str(path), mode="w", zarr_format=3)
        group.attrs.update(attrs)
        group.require_group("data")
        meta = group.require_group("meta")
        for name in ("episode_seeds", "episode_ends"):
            meta.create_array(name, shape=(0,), chunks=(LOWDIM_CHUNK_FRAMES,), dtype="int64")
        return cls(group, path, writable=True)

    @classmethod
    def open(cls, path: str | Path, mode: Literal["r", "a"] = "r") -> DemoStore:
        """Open an existing store.

        Args:
            path: the store directory.
            mode: ``"r"`` read only (a half-written episode is ignored), ``"a"`` to append (a
                half-written episode is truncated).

        Raises:
            DatasetError: no store at ``path``, not a skillpoint store, or inconsistent arrays.
        """
        path = Path(path)
        if mode not in ("r", "a"):
            raise DatasetError(f"mode must be 'r' or 'a', got {mode!r}")
        if not (path / "zarr.json").is_file():
            raise DatasetError(
                f"no demonstration store at {path} (no zarr.json); record one with skillpoint collect"
            )
        try:
            group = zarr.open_group(str(path), mode="r" if mode == "r" else "r+", zarr_format=3)
        except Exception as exc:  # zarr raises several types for unreadable metadata
            raise DatasetError(f"{path} is not a readable zarr v3 store: {exc}") from exc
        return cls(group, path, writable=mode == "a")

    @classmethod
    def open_or_create(
        cls,
        path: str | Path,
        *,
        task: str,
        skill: str,
        cameras: Mapping[str, Mapping[str, Any]],
        control_hz: float,
        config: Mapping[str, Any] | None = None,
    ) -> DemoStore:
        """Open a store to resume a collection, or create it. The attributes must match the store's.

        Raises:
            DatasetError: the store exists but was collected with other attributes.
        """
        path = Path(path)
        if not path.exists():
            return cls.create(
                path, task=task, skill=skill, cameras=cameras, control_hz=control_hz, config=config
            )
        store = cls.open(path, mode="a")
        wanted = {
            "task": str(task),
            "skill": str(skill),
            "cameras": _json_ready({str(k): dict(v) for k, v in cameras.items()}, "cameras"),
            "control_hz": float(control_hz),
            "config": _json_ready(dict(config or {}), "config"),
        }
        differs = [k for k, v in wanted.items() if store.attrs.get(k) != v]
        if differs:
            raise DatasetError(
                f"{path} was recorded with different {', '.join(differs)}; resume with the same settings, "
                "or write to another --out"
            )
        return store

    def _check_format(self) -> None:
        attrs = self._group.attrs
        if attrs.get("format") != STORE_FORMAT:
            raise DatasetError(f"{self.path} is a zarr store but not a skillpoint demonstration store")
        if attrs.get("version") != STORE_VERSION:
            raise DatasetError(
                f"{self.path} has store version {attrs.get('version')}; "
                f"this skillpoint reads version {STORE_VERSION}"
            )
        if (
            "data" not in self._group
            or "meta" not in self._group
            or "episode_ends" not in self._group["meta"]
        ):
            raise DatasetError(f"{self.path} lacks data/ or meta/episode_ends; the store is corrupt")

    def _recover(self) -> None:
        """Read the commit record and drop (``"a"``) or ignore (``"r"``) a half-written episode."""
        meta = self._group["meta"]
        ends = np.asarray(meta["episode_ends"][:], dtype=np.int64)
        if ends.size and (ends[0] <= 0 or np.any(np.diff(ends) <= 0)):
            raise DatasetError(
                f"{self.path}: meta/episode_ends is not strictly increasing; the store is corrupt"
            )
        n_frames = int(ends[-1]) if ends.size else 0
        seeds = meta["episode_seeds"]
        if seeds.shape[0] < ends.size:
            raise DatasetError(
                f"{self.path}: meta/episode_seeds is shorter than meta/episode_ends; the store is corrupt"
            )
        extra = 0
        for key, arr in self._arrays().items():
            if arr.shape[0] < n_frames:
                raise DatasetError(
                    f"{self.path}: data/{key} has {arr.shape[0]} frames but meta/episode_ends records "
                    f"{n_frames}; the store is corrupt"
                )
            extra = max(extra, arr.shape[0] - n_frames)
        self.truncated_frames = extra
        if self.writable:
            for key, arr in self._arrays().items():
                if ends.size == 0:
                    del self._group["data"][key]  # nothing committed: the schema is not fixed yet
                elif arr.shape[0] > n_frames:
                    arr.resize((n_frames, *arr.shape[1:]))
            if seeds.shape[0] > ends.size:
                seeds.resize((ends.size,))
        self._ends = ends
        self._seeds = np.asarray(seeds[: ends.size], dtype=np.int64)
        self._n_frames = n_frames

    def _arrays(self) -> dict[str, zarr.Array]:
        return {name: arr for name, arr in self._group["data"].arrays()}

    # ---- reading ---------------------------------------------------------------------------------

    @property
    def attrs(self) -> dict[str, Any]:
        """All store attributes (format, version, task, skill, cameras, control_hz, config)."""
        return dict(self._group.attrs)

    @property
    def task(self) -> str:
        """The task the demonstrations belong to."""
        return str(self._group.attrs["task"])

    @property
    def skill(self) -> str:
        """The primitive recorded, or ``task`` for whole runs."""
        return str(self._group.attrs["skill"])

    @property
    def cameras(self) -> dict[str, dict[str, Any]]:
        """Camera name -> description, as given at creation."""
        return dict(self._group.attrs["cameras"])

    @property
    def control_hz(self) -> float:
        """Control rate of the recorded steps, Hz."""
        return float(self._group.attrs["control_hz"])

    @property
    def config(self) -> dict[str, Any]:
        """The resolved collection config."""
        return dict(self._group.attrs["config"])

    @property
    def keys(self) -> tuple[str, ...]:
        """The per-step keys stored (sorted)."""
        return tuple(sorted(self._arrays()))

    @property
    def n_episodes(self) -> int:
        """Number of finished episodes."""
        return int(self._ends.size)

    @property
    def n_steps(self) -> int:
        """Number of control steps over all finished episodes."""
        return self._n_frames

    @property
    def episode_ends(self) -> np.ndarray:
        """(E,) int64 cumulative episode ends."""
        return self._ends.copy()

    @property
    def episode_lengths(self) -> np.ndarray:
        """(E,) int64 steps per episode."""
        return np.diff(self._ends, prepend=0)

    @property
    def episode_seeds(self) -> np.ndarray:
        """(E,) int64 the seed each episode was recorded with (-1 where none was given)."""
        return self._seeds.copy()

    def shape(self, key: str) -> tuple[int, ...]:
        """Per-step shape of a key."""
        return tuple(self._array(key).shape[1:])

    def dtype(self, key: str) -> np.dtype:
        """Dtype of a key."""
        return np.dtype(str(self._array(key).dtype))

    def _array(self, key: str) -> zarr.Array:
        arrays = self._arrays()
        if key not in arrays:
            raise DatasetError(f"{self.path} has no key {key!r}; it has {sorted(arrays)}")
        return arrays[key]

    def read(self, key: str) -> np.ndarray:
        """Every finished frame of one key, in memory: (n_steps, ...)."""
        return np.asarray(self._array(key)[: self._n_frames])

    def episode(self, index: int) -> dict[str, np.ndarray]:
        """One finished episode: key -> (T_i, ...) array."""
        if not -self.n_episodes <= index < self.n_episodes:
            raise IndexError(f"episode {index} out of range; the store has {self.n_episodes}")
        index %= self.n_episodes
        start = int(self._ends[index - 1]) if index else 0
        stop = int(self._ends[index])
        return {key: np.asarray(arr[start:stop]) for key, arr in self._arrays().items()}

    # ---- writing ---------------------------------------------------------------------------------

    def episode_writer(self, seed: int | None = None) -> EpisodeWriter:
        """A buffer for one episode; `EpisodeWriter.commit` appends it to this store."""
        self._require_writable()
        return EpisodeWriter(self, seed)

    def add_episode(self, steps: Mapping[str, np.ndarray], seed: int | None = None) -> int:
        """Append one finished episode.

        Args:
            steps: key -> (T, ...) array, one row per control step; every camera of the store and
                ``action`` must be present, and after the first episode exactly the store's keys.
            seed: the seed the episode was recorded with.

        Returns:
            The new episode's index.

        Raises:
            DatasetError: a missing key, a wrong dtype or shape, unequal lengths, non-finite values,
                or actions outside [-1, 1]. Nothing is written then.
        """
        self._require_writable()
        arrays = self._validate(steps)
        existing = self._arrays()
        data = self._group["data"]
        for key, value in arrays.items():
            if key not in existing:
                existing[key] = data.create_array(
                    key,
                    shape=(0, *value.shape[1:]),
                    chunks=(self._chunk_frames(value), *value.shape[1:]),
                    dtype=value.dtype,
                )
            existing[key].append(value)
        n = next(iter(arrays.values())).shape[0]
        meta = self._group["meta"]
        meta["episode_seeds"].append(np.array([-1 if seed is None else int(seed)], dtype=np.int64))
        meta["episode_ends"].append(np.array([self._n_frames + n], dtype=np.int64))  # the commit
        self._n_frames += n
        self._ends = np.append(self._ends, self._n_frames)
        self._seeds = np.append(self._seeds, -1 if seed is None else int(seed))
        return self.n_episodes - 1

    def _chunk_frames(self, value: np.ndarray) -> int:
        return IMAGE_CHUNK_FRAMES if value.ndim == 4 else LOWDIM_CHUNK_FRAMES

    def _require_writable(self) -> None:
        if not self.writable:
            raise DatasetError(f"{self.path} is open read-only; open it with mode='a' to append")

    def _validate(self, steps: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Check one episode against the known key specs, the cameras and the store's schema."""
        arrays = {str(k): np.asarray(v) for k, v in steps.items()}
        required = [*self.cameras, ACTION_KEY]
        missing = [k for k in required if k not in arrays]
        if missing:
            raise DatasetError(
                f"episode lacks {missing}; a step needs every camera of the store and {ACTION_KEY!r}"
            )
        existing = self._arrays()
        if existing and set(existing) != set(arrays):
            raise DatasetError(
                f"episode keys {sorted(arrays)} differ from the store's {sorted(existing)}; "
                "every episode of a store must record the same keys"
            )
        lengths = {k: (v.shape[0] if v.ndim else 0) for k, v in arrays.items()}
        if len(set(lengths.values())) != 1 or min(lengths.values()) == 0:
            raise DatasetError(f"every key must have the same, non-zero number of steps; got {lengths}")
        for key, value in arrays.items():
            if key in self.cameras:
                cam = self.cameras[key]
                hw = (cam.get("height"), cam.get("width"))
                ok = value.dtype == np.uint8 and value.ndim == 4 and value.shape[3] == 3
                if not ok or (None not in hw and value.shape[1:3] != hw):
                    size = "(T, H, W, 3)" if None in hw else f"(T, {hw[0]}, {hw[1]}, 3)"
                    raise DatasetError(
                        f"camera {key!r} must be uint8 {size}, got {value.dtype} {value.shape}"
                    )
            elif key in LOWDIM_KEYS:
                spec = LOWDIM_KEYS[key]
                if value.dtype != np.dtype(spec.dtype) or value.shape[1:] != spec.shape:
                    raise DatasetError(
                        f"{key!r} ({spec.description}) must be {spec.dtype} "
                        f"(T, {', '.join(map(str, spec.shape))}), got {value.dtype} {value.shape}"
                    )
            if key in existing:
                arr = existing[key]
                if tuple(arr.shape[1:]) != value.shape[1:] or np.dtype(str(arr.dtype)) != value.dtype:
                    raise DatasetError(
                        f"{key!r} is {value.dtype} {value.shape[1:]} per step but the store holds "
                        f"{arr.dtype} {tuple(arr.shape[1:])}"
                    )
            if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
                raise DatasetError(f"{key!r} holds NaN or inf values")
        action = arrays[ACTION_KEY]
        if action.dtype.kind != "f" or np.abs(action).max() > ACTION_LIMIT:
            raise DatasetError(
                f"actions must be floats normalised to [-1, 1] by the env's action space; "
                f"got {action.dtype} in [{action.min():.3g}, {action.max():.3g}]"
            )
        return arrays

    def __repr__(self) -> str:
        return (
            f"DemoStore({str(self.path)!r}, skill={self.skill!r}, episodes={self.n_episodes}, "
            f"steps={self.n_steps}, keys={list(self.keys)})"
        )


class EpisodeWriter:
    """Buffers one episode in memory; `commit` appends it to the store in one go.

    Nothing reaches the disk before `commit`, so an episode that is abandoned (an exception, a
    failed demonstration) is simply dropped with `discard` or by letting the writer go.
    """

    def __init__(self, store: DemoStore, seed: int | None) -> None:
        self._store = store
        self.seed = seed
        self._steps: dict[str, list[np.ndarray]] = {}
        self._n = 0
        self.committed = False

    def __len__(self) -> int:
        return self._n

    def add_step(self, step: Mapping[str, Any] | None = None, **arrays: Any) -> None:
        """Buffer one control step: key -> per-step array (e.g. ``wrist`` (H, W, 3) uint8, ``action`` (5,)).

        Keys may be given as a mapping, as keyword arguments, or both. Every step must give the same
        keys as the first. Known low-dim keys (`LOWDIM_KEYS`) are cast to float32 and reshaped to
        their per-step shape (so ``gripper=0.04`` becomes ``(1,)``); images must already be uint8.
        """
        if self.committed:
            raise DatasetError(
                "this episode was already committed; start a new one with store.episode_writer()"
            )
        values = {**(step or {}), **arrays}
        if self._n and set(values) != set(self._steps):
            raise DatasetError(
                f"step keys {sorted(values)} differ from the first step's {sorted(self._steps)}"
            )
        for key, value in values.items():
            spec = LOWDIM_KEYS.get(key)
            if spec is not None:  # the sim computes in float64 and may pass a scalar gripper opening
                value = np.asarray(value, dtype=spec.dtype)
                if value.size == math.prod(spec.shape):
                    value = value.reshape(spec.shape)
            self._steps.setdefault(key, []).append(np.array(value, copy=True))
        self._n += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """The buffered steps stacked: key -> (T, ...)."""
        return {key: np.stack(values) for key, values in self._steps.items()}

    def commit(self) -> int:
        """Append the buffered episode to the store; returns its index."""
        if self.committed:
            raise DatasetError("this episode was already committed")
        if not self._n:
            raise DatasetError("cannot commit an empty episode")
        index = self._store.add_episode(self.arrays(), seed=self.seed)
        self.committed = True
        self._steps.clear()
        return index

    def discard(self) -> None:
        """Drop the buffered steps."""
        self._steps.clear()
        self._n = 0


def merge_stores(out: str | Path, sources: Sequence[str | Path]) -> DemoStore:
    """A new store at ``out`` holding every episode of ``sources``, in order.

    E.g. the demonstrations and a round of corrective data
    (`skillpoint.data.collect.CollectConfig.corrective`). The sources must be of one skill, task,
    camera set-up and control rate; the new store's config
    lists each source's path and config under ``merged``.

    Raises:
        DatasetError: no sources, ``out`` exists, or the sources differ in what they recorded.
    """
    if not sources:
        raise DatasetError("merge needs at least one store")
    stores = [DemoStore.open(s) for s in sources]
    first = stores[0].attrs
    for store in stores[1:]:
        differs = [
            k for k in ("task", "skill", "cameras", "control_hz") if store.attrs.get(k) != first.get(k)
        ]
        if differs:
            raise DatasetError(
                f"{store.path} differs from {stores[0].path} in {', '.join(differs)}: not merged"
            )
    merged = DemoStore.create(
        out,
        task=first["task"],
        skill=first["skill"],
        cameras=first["cameras"],
        control_hz=first["control_hz"],
        config={"merged": [{"path": str(s.path), "config": s.attrs.get("config", {})} for s in stores]},
    )
    for store in stores:
        seeds = store.episode_seeds
        for i in range(store.n_episodes):
            merged.add_episode(store.episode(i), seed=None if seeds[i] < 0 else int(seeds[i]))
    return merged
