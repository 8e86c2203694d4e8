"""Read a local LeRobotDataset v3.0 for training (`open_lerobot` -> `LeRobotSource`).

Reading goes through a key map ``{LeRobot key: skillpoint key}`` (a LeRobot key is a
`skillpoint.data.lerobot.format.KeySource`: a feature name, optionally with a slice of its last axis,
``observation.state[0:4]``, ``observation.state[4:]`` or one index ``observation.state[4]``, kept as a
1-vector). A map is laid over the dataset's own mapping: the ``skillpoint`` one for an exported
dataset, else the conventional names (``observation.images.top`` -> ``top``, ``observation.state`` ->
``state``, ``action`` -> ``action``); an entry of the map replaces the one for the same skillpoint key.
Images decode with PyAV and are used at their stored size; everything is read into memory, as for a
zarr store. Checked by hand against lerobot 0.4.4 (not a dependency): a dataset it wrote (AV1 video, a
PNG ``image`` feature) reads here.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from skillpoint.data.lerobot.format import IMAGES_PREFIX, INDEX_FEATURES, INFO_PATH, VIDEO_PATH, KeySource
from skillpoint.data.store import ACTION_KEY
from skillpoint.errors import ConfigError, DatasetError, import_optional


def parse_key_map(text: str) -> dict[str, str]:
    """Parse ``LEROBOT_KEY=OUR_KEY,...`` (the CLI's ``--map``) into ``{LeRobot key: skillpoint key}``.

    Example: ``observation.images.top=front,observation.state[0:4]=ee_pose,observation.state[4]=gripper``.

    Raises:
        ConfigError: an entry is not ``k=v`` or a LeRobot key is malformed.
    """
    out: dict[str, str] = {}
    for entry in (e.strip() for e in text.split(",")):
        if not entry:
            continue
        lerobot_key, sep, our_key = (s.strip() for s in entry.partition("="))
        if not sep or not lerobot_key or not our_key:
            raise ConfigError(
                f"--map entry {entry!r} is not LEROBOT_KEY=OUR_KEY, e.g. observation.state[0:4]=ee_pose"
            )
        KeySource.parse(lerobot_key)
        if lerobot_key in out:
            raise ConfigError(f"--map names {lerobot_key!r} twice; give each LeRobot key once")
        out[lerobot_key] = our_key
    return out


def open_lerobot(
    root: str | Path,
    key_map: Mapping[str, str] | None = None,
    required: Sequence[str] = (),
) -> LeRobotSource:
    """Open a local LeRobotDataset v3.0 directory as skillpoint keys.

    Args:
        root: the dataset directory (holding ``meta/info.json``).
        key_map: ``{LeRobot key: skillpoint key}`` laid over the dataset's own mapping (module docstring).
        required: skillpoint keys the caller will read (the policy's cameras, low-dim keys and
            ``action``); each must have a source.

    Raises:
        DatasetError: no v3 dataset at ``root``, a mapped feature it does not have or a slice outside
            it, or a required key with no source (the message lists the dataset's features).
        ConfigError: the map is malformed (a key mapped twice, a bad slice).
    """
    root = Path(root).expanduser()
    info = _read_info(root)
    features: dict[str, dict[str, Any]] = info["features"]
    sources = {our: KeySource.parse(text) for text, our in _default_key_map(info).items()}
    given: dict[str, str] = {}
    for text, our in (key_map or {}).items():
        if our in given:
            raise ConfigError(f"the key map gives {our!r} twice ({given[our]!r} and {text!r}); map it once")
        given[our] = text
        sources[our] = KeySource.parse(text)

    for our, source in sources.items():
        ft = features.get(source.feature)
        if ft is None:
            raise DatasetError(
                f"{root} has no LeRobot feature {source.feature!r} (mapped to {our!r}); "
                f"it has: {_describe(features)}"
            )
        if source.start is None and source.stop is None:
            continue
        if ft["dtype"] in ("video", "image"):
            raise ConfigError(f"{source} slices a camera; map the whole feature {source.feature!r}")
        size = ft["shape"][-1] if ft["shape"] else 1
        start, stop = source.start or 0, size if source.stop is None else source.stop
        if not 0 <= start < stop <= size:
            raise DatasetError(
                f"{source} (mapped to {our!r}) is outside {source.feature!r}, which has {size} values"
            )
    missing = [k for k in required if k not in sources]
    if missing:
        mapping = ", ".join(f"{s}={k}" for k, s in sorted(sources.items())) or "none"
        raise DatasetError(
            f"{root} has nothing for {missing} (key map: {mapping}); its LeRobot features are: "
            f"{_describe(features)}. Map them with --map LEROBOT_KEY=OUR_KEY (e.g. "
            "observation.state[0:4]=ee_pose), or train on keys it has (--image-keys / --lowdim-keys)"
        )
    return LeRobotSource(root, info, sources)


def _read_info(root: Path) -> dict[str, Any]:
    path = root / INFO_PATH
    if not path.is_file():
        raise DatasetError(
            f"no LeRobot dataset at {root} (no {INFO_PATH}); give the dataset's root directory"
        )
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path} is not readable JSON: {exc}") from exc
    version = str(info.get("codebase_version", ""))
    if not version.startswith("v3."):
        raise DatasetError(
            f"{root} is LeRobotDataset {version or 'of unknown version'}; skillpoint reads v3.x. Convert it "
            "with LeRobot's `python -m lerobot.datasets.v30.convert_dataset_v21_to_v30`"
        )
    if not isinstance(info.get("features"), dict) or not info.get("fps"):
        raise DatasetError(f"{path} lacks features or fps; the dataset is corrupt")
    return info


def _default_key_map(info: Mapping[str, Any]) -> dict[str, str]:
    """The dataset's own ``{LeRobot key: skillpoint key}``: skillpoint's record, else conventional names."""
    recorded = info.get("skillpoint", {}).get("key_map")
    if recorded:
        return dict(recorded)
    by_name: dict[str, list[str]] = {}
    for key, ft in info["features"].items():
        if key in INDEX_FEATURES:
            continue
        if ft["dtype"] in ("video", "image"):
            name = key.removeprefix(IMAGES_PREFIX).rsplit(".", 1)[-1]
        elif ft["dtype"] not in ("string", "audio") and (key == ACTION_KEY or key.startswith("observation.")):
            name = key.removeprefix("observation.")
        else:
            continue
        by_name.setdefault(name, []).append(key)
    return {keys[0]: name for name, keys in by_name.items() if len(keys) == 1}  # ambiguous names need a map


def _describe(features: Mapping[str, Mapping[str, Any]]) -> str:
    return ", ".join(
        f"{k} ({ft['dtype']} {list(ft['shape'])})" for k, ft in features.items() if k not in INDEX_FEATURES
    )


class LeRobotSource:
    """A local LeRobotDataset v3.0 seen through a key map: a `skillpoint.data.dataset.DemoSource`.

    Episodes are in ``episode_index`` order and renumbered 0..E-1; frames in ``frame_index`` order.
    Low-dim columns are read when the dataset is opened; a camera is decoded when it is read.

    Attributes:
        path: the dataset directory.
        info: its ``meta/info.json``.
        sources: skillpoint key -> where it comes from.
    """

    def __init__(self, root: Path, info: dict[str, Any], sources: Mapping[str, KeySource]) -> None:
        pa = import_optional("pyarrow", "lerobot")
        self.path = root
        self.info = info
        self.sources = dict(sources)
        self._features: dict[str, dict[str, Any]] = info["features"]
        numeric = sorted(
            {
                s.feature
                for s in self.sources.values()
                if self._features[s.feature]["dtype"] not in ("video", "image")
            }
        )
        table = _read_tables(root / "data", ["index", "episode_index", "frame_index", "timestamp", *numeric])
        episode = _column(pa, table, "episode_index").reshape(-1).astype(np.int64)  # (T,)
        order = np.lexsort((_column(pa, table, "frame_index").reshape(-1), episode))  # (T,) sorted frames
        self._rows = order  # row of the data table for each frame, in our order
        self._episode_ids, counts = np.unique(episode[order], return_counts=True)
        self._ends = np.cumsum(counts).astype(np.int64)
        self._timestamps = _column(pa, table, "timestamp").reshape(-1)[order].astype(np.float64)  # (T,) s
        self._columns = {f: _column(pa, table, f)[order] for f in numeric}  # (T, ...)

    @property
    def keys(self) -> tuple[str, ...]:
        """The skillpoint keys that have a source (sorted)."""
        return tuple(sorted(self.sources))

    @property
    def key_map(self) -> dict[str, str]:
        """The effective ``{LeRobot key: skillpoint key}``."""
        return {str(s): k for k, s in sorted(self.sources.items())}

    @property
    def n_episodes(self) -> int:
        """Number of episodes."""
        return int(self._ends.size)

    @property
    def n_steps(self) -> int:
        """Number of frames over all episodes."""
        return int(self._ends[-1]) if self._ends.size else 0

    @property
    def episode_ends(self) -> np.ndarray:
        """(E,) int64 cumulative episode ends."""
        return self._ends.copy()

    @property
    def control_hz(self) -> float:
        """The dataset's fps."""
        return float(self.info["fps"])

    @property
    def skill(self) -> str:
        """The skill of an exported store, else ``"lerobot"``."""
        return str(self.info.get("skillpoint", {}).get("store_attrs", {}).get("skill", "lerobot"))

    def shape(self, key: str) -> tuple[int, ...]:
        """Per-frame shape of a key: (H, W, 3) for a camera, (D,) for a (sliced) vector."""
        source = self._source(key)
        ft = self._features[source.feature]
        if ft["dtype"] in ("video", "image"):
            return _camera_shape(ft)
        shape = tuple(int(n) for n in ft["shape"]) or (1,)
        return (*shape[:-1], len(range(shape[-1])[source.start : source.stop]))

    def read(self, key: str) -> np.ndarray:
        """Every frame of one key, in memory: uint8 (T, H, W, 3) for a camera, float32 (T, D) otherwise."""
        source = self._source(key)
        dtype = self._features[source.feature]["dtype"]
        if dtype == "video":
            return self._read_video(source.feature)
        if dtype == "image":
            return self._read_images(source.feature)
        values = self._columns[source.feature]  # (T, ...) or (T,)
        values = values.reshape(values.shape[0], 1) if values.ndim == 1 else values
        return np.ascontiguousarray(values[..., source.start : source.stop], dtype=np.float32)

    def _source(self, key: str) -> KeySource:
        if key not in self.sources:
            raise DatasetError(
                f"{self.path} has no key {key!r}; it has {list(self.keys)} (key map {self.key_map})"
            )
        return self.sources[key]

    def _read_video(self, feature: str) -> np.ndarray:
        """Decode a camera's files and pick, for each frame, the one at from_timestamp + timestamp."""
        pa = import_optional("pyarrow", "lerobot")
        prefix = f"videos/{feature}/"
        episodes = _read_tables(
            self.path / "meta" / "episodes",
            ["episode_index", prefix + "chunk_index", prefix + "file_index", prefix + "from_timestamp"],
        )
        ids = _column(pa, episodes, "episode_index").reshape(-1)
        where = {
            int(e): (int(c), int(f), float(t))
            for e, c, f, t in zip(
                ids,
                _column(pa, episodes, prefix + "chunk_index").reshape(-1),
                _column(pa, episodes, prefix + "file_index").reshape(-1),
                _column(pa, episodes, prefix + "from_timestamp").reshape(-1),
                strict=True,
            )
        }
        lacking = [int(e) for e in self._episode_ids if int(e) not in where]
        if lacking:
            raise DatasetError(
                f"{self.path}: meta/episodes has no {feature} video for episodes {lacking[:5]}"
            )
        by_file: dict[tuple[int, int], list[int]] = {}
        for position, e in enumerate(self._episode_ids.tolist()):
            by_file.setdefault(where[e][:2], []).append(position)
        height, width, _ = _camera_shape(self._features[feature])
        out = np.empty((self.n_steps, height, width, 3), dtype=np.uint8)  # (T, H, W, 3)
        template = self.info.get("video_path") or VIDEO_PATH
        tolerance_s = 0.5 / self.control_hz  # the nearest decoded frame must be this frame's
        starts = np.concatenate([[0], self._ends[:-1]])
        for (chunk, file), positions in sorted(by_file.items()):
            path = self.path / template.format(video_key=feature, chunk_index=chunk, file_index=file)
            frames, times = _decode_video(path)  # (N, H, W, 3), (N,) s
            if frames.shape[1:3] != (height, width):
                raise DatasetError(
                    f"{path} holds {frames.shape[1:3]} frames; info.json says {(height, width)}"
                )
            for p in positions:
                rows = slice(int(starts[p]), int(self._ends[p]))
                wanted = where[int(self._episode_ids[p])][2] + self._timestamps[rows]  # (L,) s
                nearest = _nearest(times, wanted)
                late = np.abs(times[nearest] - wanted) > tolerance_s
                if late.any():
                    raise DatasetError(
                        f"{path} has no frame within {tolerance_s:.3f} s of "
                        f"{wanted[late][:3].round(4).tolist()} s (episode {int(self._episode_ids[p])}); "
                        "the video and the episode metadata disagree"
                    )
                out[rows] = frames[nearest]
        return out

    def _read_images(self, feature: str) -> np.ndarray:
        """Decode an ``image`` feature: PNG/JPEG bytes in the data table (``{"bytes", "path"}`` structs)."""
        av = import_optional("av", "lerobot")
        pa = import_optional("pyarrow", "lerobot")
        table = _read_tables(self.path / "data", ["index", "episode_index", "frame_index", feature])
        if table.num_rows != self._rows.size:
            raise DatasetError(f"{self.path}: the data files changed while reading; open the dataset again")
        column = table.column(feature).combine_chunks()
        images = column.field("bytes") if pa.types.is_struct(column.type) else column
        out = []
        for row in self._rows.tolist():
            data = images[row].as_py()
            if data is None:
                raise DatasetError(f"{self.path}: {feature} of row {row} holds no image bytes")
            with av.open(io.BytesIO(data)) as container:
                out.append(next(container.decode(video=0)).to_ndarray(format="rgb24"))
        return np.stack(out)  # (T, H, W, 3)

    def __repr__(self) -> str:
        return (
            f"LeRobotSource({str(self.path)!r}, episodes={self.n_episodes}, steps={self.n_steps}, "
            f"keys={list(self.keys)})"
        )


def _camera_shape(ft: Mapping[str, Any]) -> tuple[int, int, int]:
    """(H, W, C) of a camera feature; LeRobot writes (H, W, C), some ported v2.0 datasets (C, H, W)."""
    shape = tuple(int(n) for n in ft["shape"])
    if len(shape) != 3:
        raise DatasetError(f"a camera feature has a 3-D shape; got {list(shape)}")
    names = ft.get("names") or []
    return (shape[1], shape[2], shape[0]) if names and names[0] in ("channel", "channels") else shape


def _read_tables(directory: Path, columns: Sequence[str]) -> Any:
    """The ``chunk-*/file-*.parquet`` files under ``directory``, concatenated, with only ``columns``."""
    pa = import_optional("pyarrow", "lerobot")
    pq = import_optional("pyarrow.parquet", "lerobot")
    paths = sorted(directory.glob("*/*.parquet"))
    if not paths:
        raise DatasetError(f"no parquet files under {directory}; the dataset is incomplete")
    tables = []
    for path in paths:
        try:
            tables.append(pq.read_table(path, columns=list(columns)))
        except (OSError, KeyError, pa.ArrowException) as exc:
            raise DatasetError(f"cannot read {columns} from {path}: {exc}") from exc
    return pa.concat_tables(tables)


def _column(pa: Any, table: Any, name: str) -> np.ndarray:
    """A column as numpy: (T,) for scalars, (T, D, ...) for (fixed-size) lists, as LeRobot stores vectors."""
    pc = import_optional("pyarrow.compute", "lerobot")
    array = table.column(name).combine_chunks()
    shape = [len(array)]
    while pa.types.is_list(array.type) or pa.types.is_fixed_size_list(array.type):
        lengths = pc.list_value_length(array)
        if len(array) and pc.min_max(lengths).as_py() != {
            "min": lengths[0].as_py(),
            "max": lengths[0].as_py(),
        }:
            raise DatasetError(
                f"column {name!r} holds lists of unequal length; a LeRobot vector has one size"
            )
        shape.append(lengths[0].as_py() if len(array) else 0)
        array = array.flatten()
    return array.to_numpy(zero_copy_only=False).reshape(shape)


def _nearest(times: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Index into sorted ``times`` of the entry nearest each ``wanted`` value."""
    right = np.clip(np.searchsorted(times, wanted), 0, times.size - 1)
    left = np.clip(right - 1, 0, times.size - 1)
    return np.where(np.abs(times[left] - wanted) <= np.abs(times[right] - wanted), left, right)


def _decode_video(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Every frame of an mp4 as uint8 (N, H, W, 3) RGB, with its presentation time (N,) in seconds, sorted."""
    av = import_optional("av", "lerobot")
    if not path.is_file():
        raise DatasetError(f"{path} is missing; the dataset's videos are incomplete")
    frames, times = [], []
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            for frame in container.decode(stream):
                if frame.pts is None:
                    continue
                frames.append(frame.to_ndarray(format="rgb24"))
                times.append(float(frame.pts * stream.time_base))
    except (av.error.FFmpegError, IndexError) as exc:
        raise DatasetError(f"cannot decode {path}: {exc}") from exc
    if not frames:
        raise DatasetError(f"{path} holds no video frames")
    order = np.argsort(times, kind="stable")
    return np.stack(frames)[order], np.asarray(times)[order]
