"""LeRobotDataset v3.0 in and out: export a demonstration store, read a local dataset for training.

The layout is LeRobot's codebase v3.0, as written by huggingface/lerobot
(``src/lerobot/datasets/utils.py`` path templates and ``create_empty_dataset_info``,
``dataset_metadata.py`` episode rows, ``video_utils.py`` video ``info``,
``compute_stats.py`` statistics, ``v30/convert_dataset_v21_to_v30.py``), and checked by hand against
lerobot 0.4.4 (not a dependency): its ``LeRobotDataset`` loads an export (metadata, frames,
``delta_timestamps`` with padding), and a dataset it wrote (AV1 video, a PNG ``image`` feature) reads here::

    <dir>/meta/info.json                            codebase_version, fps, counts, path templates, features
    <dir>/meta/stats.json                           per feature: min, max, mean, std, count
    <dir>/meta/tasks.parquet                        task_index, with the task string as the pandas index
    <dir>/meta/episodes/chunk-000/file-000.parquet  one row per episode: tasks, length, frame range,
                                                    each camera's file and time span, stats/<feature>/<stat>
    <dir>/data/chunk-000/file-000.parquet           one row per frame: observation.state, action, timestamp,
                                                    frame_index, episode_index, index, task_index
    <dir>/videos/observation.images.<camera>/chunk-000/file-000.mp4    every episode of one camera, in order

Keys. `export_lerobot` names what a LeRobot policy reads: each camera ``observation.images.<camera>``,
the low-dimensional observation keys concatenated into one ``observation.state`` (``ee_pose``,
``ee_pose_rel``, ``gripper``, ``wrench``, then any other key by name; ``names`` labels every
dimension), and ``action``. ``info.json["skillpoint"]["key_map"]`` records the way back, e.g.
``{"observation.state[0:4]": "ee_pose", "observation.images.wrist": "wrist", "action": "action"}``, so
training on an exported dataset needs no map.

Reading (`open_lerobot`) goes the other way through a key map ``{LeRobot key: skillpoint key}``. A
LeRobot key is a feature name, optionally with a slice of its last axis: ``observation.state[0:4]``,
``observation.state[4:]`` or one index ``observation.state[4]`` (kept as a 1-vector). A map is laid
over the dataset's own mapping: the ``skillpoint`` one for an exported dataset, else the conventional
names (``observation.images.top`` -> ``top``, ``observation.state`` -> ``state``, ``action`` ->
``action``); an entry of the map replaces the one for the same skillpoint key. Images decode with
PyAV and are used at their stored size; everything is read into memory, as for a zarr store.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from skillpoint.data.store import ACTION_KEY, DemoStore
from skillpoint.errors import ConfigError, DatasetError, import_optional

CODEBASE_VERSION = "v3.0"
"""The LeRobotDataset format version written, and the major version read."""
CHUNKS_SIZE = 1000
"""LeRobot's ``DEFAULT_CHUNK_SIZE``: files per chunk directory."""
DATA_FILES_SIZE_IN_MB = 100
"""LeRobot's ``DEFAULT_DATA_FILE_SIZE_IN_MB``, recorded in info.json (an export writes one data file)."""
VIDEO_FILES_SIZE_IN_MB = 200
"""LeRobot's ``DEFAULT_VIDEO_FILE_SIZE_IN_MB``, recorded in info.json (an export writes one per camera)."""
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
IMAGES_PREFIX = "observation.images."
STATE_FEATURE = "observation.state"
INDEX_FEATURES: dict[str, str] = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}
"""LeRobot's ``DEFAULT_FEATURES``: the per-frame bookkeeping columns every dataset has, shape (1,)."""

STATE_ORDER: tuple[str, ...] = ("ee_pose", "ee_pose_rel", "gripper", "wrench")
"""Order of our low-dim keys in ``observation.state``; other keys follow, sorted by name."""
DIM_NAMES: dict[str, tuple[str, ...]] = {
    "ee_pose": ("ee_x", "ee_y", "ee_z", "ee_yaw"),
    "ee_pose_rel": ("ee_rel_x", "ee_rel_y", "ee_rel_z", "ee_rel_yaw"),
    "gripper": ("gripper_opening",),
    "wrench": ("force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z"),
    "action": ("dx", "dy", "dz", "dyaw", "gripper"),
}
"""``names`` of each dimension in info.json; a key not listed gets ``<key>_<i>``."""


@dataclass(frozen=True)
class VideoCodec:
    """How camera streams are encoded.

    Attributes:
        encoder: the FFmpeg encoder PyAV opens.
        crf: constant rate factor (lower: closer to the images, larger files).
        gop: frames between key frames; LeRobot's 2 keeps random access (its training loader) cheap.
    """

    encoder: str
    crf: int
    gop: int = 2


CODECS: dict[str, VideoCodec] = {
    "h264": VideoCodec("libx264", crf=18),
    "libsvtav1": VideoCodec("libsvtav1", crf=30),
}
"""Codecs by LeRobot's ``vcodec`` name. Measured on the demo pick store (320 frames of 96x96 per
camera): h264 crf 18 differs from the images by 1.3-2.0 levels of 255 on average (mean absolute error,
per camera) and encodes a camera in 0.2 s; libsvtav1 crf 30 (LeRobot's default) by 1.5 levels on the
front camera, in 0.5 s. Both yuv420p, which every player reads."""
PIX_FMT = "yuv420p"


# ---- export ---------------------------------------------------------------------------------------


def export_lerobot(
    store_path: str | Path,
    out_dir: str | Path,
    *,
    task: str | None = None,
    robot_type: str = "skillpoint",
    codec: str = "h264",
    overwrite: bool = False,
) -> Path:
    """Write a demonstration store as a LeRobotDataset v3.0 directory.

    The dataset is written beside ``out_dir`` first and moved into place when complete, so an
    interrupted export leaves nothing half-written behind. With ``overwrite`` the old dataset is
    moved aside (``.<name>.old``), the new one moved in, and only then is the old one deleted: an
    interruption at any point leaves a whole dataset at ``out_dir`` (the old one is put back if the
    new one did not move in), and an export killed between the two moves is undone by the next export
    into the same ``out_dir``, which puts the old dataset back before anything else.

    Args:
        store_path: the zarr store (`DemoStore`).
        out_dir: the dataset directory to write (the LeRobot ``root``).
        task: the task string of every episode (LeRobot's language instruction); default
            ``"<skill> (<task>)"`` from the store, e.g. ``"pick (gear-3-shuffled)"``.
        robot_type: info.json's ``robot_type``.
        codec: camera stream codec, a key of `CODECS`.
        overwrite: replace an existing ``out_dir``.

    Returns:
        ``out_dir``.

    Raises:
        DatasetError: the store is empty or cannot be expressed in the format (a non-integer control
            rate, odd image sizes), or ``out_dir`` exists and ``overwrite`` is false.
        ConfigError: an unknown codec.
        MissingExtraError: pyarrow or av is not installed (``pip install 'skillpoint[lerobot]'``).
    """
    if codec not in CODECS:
        raise ConfigError(f"codec must be one of {', '.join(map(repr, CODECS))}; got {codec!r}")
    store = DemoStore.open(store_path)
    if store.n_episodes == 0:
        raise DatasetError(f"{store.path} has no finished episode; record some with skillpoint collect")
    if not float(store.control_hz).is_integer():
        raise DatasetError(
            f"{store.path} was recorded at {store.control_hz} Hz; LeRobot datasets need an integer fps"
        )
    out = Path(out_dir)
    aside = out.with_name(f".{out.name}.old")
    _finish_interrupted_swap(out, aside)
    if out.exists() and not overwrite:
        raise DatasetError(f"{out} already exists; choose another output directory or overwrite it")
    partial = out.with_name(f".{out.name}.partial")
    shutil.rmtree(partial, ignore_errors=True)
    try:
        _write_dataset(store, partial, task or f"{store.skill} ({store.task})", robot_type, CODECS[codec])
        _swap_in(partial, out, aside)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return out


def _swap_in(new: Path, out: Path, aside: Path) -> None:
    """Move the finished dataset ``new`` to ``out``; an old one there is moved aside, deleted last."""
    if not out.exists():
        os.replace(new, out)
        return
    os.replace(out, aside)
    try:
        os.replace(new, out)
    except BaseException:
        if not out.exists():  # the new one did not move in: the old one goes back
            os.replace(aside, out)
        raise
    shutil.rmtree(aside)


def _finish_interrupted_swap(out: Path, aside: Path) -> None:
    """Undo what a killed `_swap_in` left behind.

    The old dataset aside and nothing at ``out``: it goes back. The old one aside beside the new one
    (killed while deleting it): it is deleted.
    """
    if not aside.exists():
        return
    if out.exists():
        shutil.rmtree(aside)
    else:
        os.replace(aside, out)


def _write_dataset(store: DemoStore, root: Path, task: str, robot_type: str, codec: VideoCodec) -> None:
    pa = import_optional("pyarrow", "lerobot")
    pq = import_optional("pyarrow.parquet", "lerobot")
    fps = int(store.control_hz)
    n_frames, lengths = store.n_steps, store.episode_lengths
    starts = store.episode_ends - lengths
    cameras = [k for k in store.cameras if k in store.keys]
    state_keys = sorted(
        (k for k in store.keys if k not in cameras and k != ACTION_KEY),
        key=lambda k: (STATE_ORDER.index(k) if k in STATE_ORDER else len(STATE_ORDER), k),
    )
    for key in (*state_keys, ACTION_KEY):
        if store.dtype(key).kind not in "biuf":
            raise DatasetError(f"{key!r} is {store.dtype(key)}; LeRobot features hold numbers")

    # Per-frame columns: (T, D) float32 vectors, then LeRobot's bookkeeping columns (T,).
    key_map: dict[str, str] = {}
    columns: dict[str, np.ndarray] = {}
    names: dict[str, list[str]] = {}
    if state_keys:
        parts, offset = [], 0
        for key in state_keys:
            part = store.read(key).reshape(n_frames, -1).astype(np.float32)  # (T, D_key)
            key_map[f"{STATE_FEATURE}[{offset}:{offset + part.shape[1]}]"] = key
            names.setdefault(STATE_FEATURE, []).extend(_dim_names(key, part.shape[1]))
            parts.append(part)
            offset += part.shape[1]
        columns[STATE_FEATURE] = np.concatenate(parts, axis=1)  # (T, D)
    columns[ACTION_KEY] = store.read(ACTION_KEY).reshape(n_frames, -1).astype(np.float32)  # (T, A)
    names[ACTION_KEY] = _dim_names(ACTION_KEY, columns[ACTION_KEY].shape[1])
    key_map[ACTION_KEY] = ACTION_KEY
    episode_index = np.repeat(np.arange(store.n_episodes), lengths)  # (T,)
    frame_index = np.arange(n_frames) - np.repeat(starts, lengths)
    columns.update(
        timestamp=(frame_index / fps).astype(np.float32),
        frame_index=frame_index.astype(np.int64),
        episode_index=episode_index.astype(np.int64),
        index=np.arange(n_frames, dtype=np.int64),
        task_index=np.zeros(n_frames, dtype=np.int64),
    )
    features: dict[str, dict[str, Any]] = {
        key: {"dtype": "float32", "shape": [columns[key].shape[1]], "names": names[key]} for key in names
    }

    # Camera streams: one mp4 per camera, every episode in order, frame i at i / fps seconds.
    images: dict[str, np.ndarray] = {}
    for camera in cameras:
        frames = store.read(camera)  # (T, H, W, 3) uint8
        feature = IMAGES_PREFIX + camera
        info = _encode_video(
            frames, root / VIDEO_PATH.format(video_key=feature, chunk_index=0, file_index=0), fps, codec
        )
        features[feature] = {
            "dtype": "video",
            "shape": list(frames.shape[1:]),
            "names": ["height", "width", "channels"],
            "info": info,
        }
        key_map[feature] = camera
        images[feature] = frames
    features.update({k: {"dtype": dtype, "shape": [1], "names": None} for k, dtype in INDEX_FEATURES.items()})

    # data/: one row per frame.
    data = pa.table({k: _arrow_column(pa, columns[k]) for k in (*names, *INDEX_FEATURES)})
    data = data.replace_schema_metadata({"huggingface": json.dumps(_hf_features(features))})
    _write_parquet(pq, data, root / DATA_PATH.format(chunk_index=0, file_index=0))

    # meta/episodes/: one row per episode, with its statistics flattened as stats/<feature>/<stat>.
    rows, histograms = [], {}
    for e, (start, length) in enumerate(zip(starts.tolist(), lengths.tolist(), strict=True)):
        frames_e = slice(start, start + length)
        row: dict[str, Any] = {
            "episode_index": e,
            "tasks": [task],
            "length": length,
            "data/chunk_index": 0,
            "data/file_index": 0,
            "dataset_from_index": start,
            "dataset_to_index": start + length,
        }
        for feature in images:
            row[f"videos/{feature}/chunk_index"] = 0
            row[f"videos/{feature}/file_index"] = 0
            row[f"videos/{feature}/from_timestamp"] = start / fps
            row[f"videos/{feature}/to_timestamp"] = (start + length) / fps
        stats_e = {k: _vector_stats(v[frames_e]) for k, v in columns.items()}
        for feature, camera_frames in images.items():
            histograms.setdefault(feature, []).append(_pixel_histogram(camera_frames[frames_e]))
            stats_e[feature] = _image_stats(histograms[feature][-1], length)
        for feature, stats in stats_e.items():
            row.update({f"stats/{feature}/{name}": value for name, value in stats.items()})
        row["meta/episodes/chunk_index"] = 0
        row["meta/episodes/file_index"] = 0
        rows.append(row)
    _write_parquet(pq, pa.Table.from_pylist(rows), root / EPISODES_PATH.format(chunk_index=0, file_index=0))

    # meta/tasks.parquet: LeRobot reads it with pandas, the task string as the index.
    tasks = pa.table({"task_index": pa.array([0], pa.int64()), "task": pa.array([task], pa.string())})
    _write_parquet(
        pq, tasks.replace_schema_metadata({"pandas": json.dumps(_pandas_task_index(pa))}), root / TASKS_PATH
    )

    stats = {k: _vector_stats(v) for k, v in columns.items()}
    stats.update({k: _image_stats(sum(h), n_frames) for k, h in histograms.items()})
    _write_json(root / STATS_PATH, stats)
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": store.n_episodes,
        "total_frames": n_frames,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": fps,
        "splits": {"train": f"0:{store.n_episodes}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if images else None,
        "features": features,
        "skillpoint": {
            "key_map": key_map,
            "store_attrs": store.attrs,
            "episode_seeds": store.episode_seeds.tolist(),
        },
    }
    _write_json(root / INFO_PATH, info)


def _dim_names(key: str, size: int) -> list[str]:
    known = DIM_NAMES.get(key, ())
    return list(known) if len(known) == size else [f"{key}_{i}" for i in range(size)]


def _arrow_column(pa: Any, values: np.ndarray) -> Any:
    """(T,) -> a scalar column; (T, D) -> fixed_size_list<D> (LeRobot's ``Sequence(length=D)``)."""
    if values.ndim == 1:
        return pa.array(values)
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])


def _hf_features(features: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The ``huggingface`` schema metadata Hugging Face `datasets` writes: the non-video features' types."""
    out: dict[str, Any] = {}
    for key, ft in features.items():
        if ft["dtype"] == "video":
            continue
        value = {"dtype": ft["dtype"], "_type": "Value"}
        out[key] = (
            value
            if key in INDEX_FEATURES
            else {"feature": value, "length": ft["shape"][0], "_type": "Sequence"}
        )
    return {"info": {"features": out}}


def _pandas_task_index(pa: Any) -> dict[str, Any]:
    """The pandas metadata under which ``pd.read_parquet`` indexes the tasks by their string.

    LeRobot's ``load_tasks`` reads ``meta/tasks.parquet`` with pandas and looks tasks up by that index
    (it writes ``DataFrame({"task_index": [...]}, index=pd.Index(tasks, name="task"))``).
    """

    def column(name: str | None, pandas_type: str, numpy_type: str) -> dict[str, Any]:
        return {"name": name, "field_name": name, "pandas_type": pandas_type, "numpy_type": numpy_type}

    return {
        "index_columns": ["task"],
        "column_indexes": [{**column(None, "unicode", "object"), "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {**column("task_index", "int64", "int64"), "metadata": None},
            {**column("task", "unicode", "object"), "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }


def _vector_stats(values: np.ndarray) -> dict[str, list]:
    """LeRobot's per-dimension statistics of (T,) or (T, D) values; ``count`` is the number of frames."""
    x = values.reshape(values.shape[0], -1).astype(np.float64)  # (T, D)
    return {
        "min": x.min(axis=0).tolist(),
        "max": x.max(axis=0).tolist(),
        "mean": x.mean(axis=0).tolist(),
        "std": x.std(axis=0).tolist(),
        "count": [int(x.shape[0])],
    }


def _pixel_histogram(frames: np.ndarray) -> np.ndarray:
    """(3, 256) counts of each value per channel of (T, H, W, 3) uint8 frames."""
    return np.stack([np.bincount(frames[..., c].ravel(), minlength=256) for c in range(frames.shape[-1])])


def _image_stats(histogram: np.ndarray, n_frames: int) -> dict[str, list]:
    """Per-channel statistics of pixels in [0, 1], shaped (3, 1, 1) as LeRobot's are, from a histogram.

    Exact, and much cheaper than reductions over float copies of every pixel (4.8 s -> 0.1 s for the
    demo pick store).
    """
    values = np.arange(histogram.shape[1]) / 255.0  # (256,)
    n = histogram.sum(axis=1)  # (3,) pixels per channel
    mean = histogram @ values / n  # (3,)
    std = np.sqrt(np.maximum(histogram @ values**2 / n - mean**2, 0.0))
    seen = histogram > 0  # (3, 256)
    low, high = seen.argmax(axis=1), histogram.shape[1] - 1 - seen[:, ::-1].argmax(axis=1)

    def per_channel(v: np.ndarray) -> list:
        return v.reshape(-1, 1, 1).tolist()  # (3, 1, 1)

    return {
        "min": per_channel(values[low]),
        "max": per_channel(values[high]),
        "mean": per_channel(mean),
        "std": per_channel(std),
        "count": [int(n_frames)],
    }


def _encode_video(frames: np.ndarray, path: Path, fps: int, codec: VideoCodec) -> dict[str, Any]:
    """Encode (T, H, W, 3) uint8 RGB frames as one mp4, frame i at i / fps s; returns LeRobot's ``info``."""
    av = import_optional("av", "lerobot")
    _, height, width, _ = frames.shape
    if height % 2 or width % 2:
        raise DatasetError(f"{PIX_FMT} video needs even image sizes; the cameras are {height}x{width}")
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with av.open(str(path), "w") as container:
            stream = container.add_stream(
                codec.encoder, rate=fps, options={"crf": str(codec.crf), "g": str(codec.gop)}
            )
            stream.width, stream.height, stream.pix_fmt = width, height, PIX_FMT
            for i, image in enumerate(frames):
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
                frame.pts, frame.time_base = i, Fraction(1, fps)
                container.mux(stream.encode(frame))
            container.mux(stream.encode())
    except (ValueError, av.error.FFmpegError) as exc:  # an encoder this FFmpeg build lacks, or refuses
        raise DatasetError(
            f"cannot encode {path.name} with {codec.encoder}: {exc}; try another codec"
        ) from exc
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": int(stream.base_rate),
            "video.channels": 3,
            "has_audio": bool(container.streams.audio),
        }


def _write_parquet(pq: Any, table: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="snappy")


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=4) + "\n")


# ---- import ---------------------------------------------------------------------------------------

_SOURCE = re.compile(r"^(?P<feature>[^\[\]\s]+)(?:\[(?P<start>\d*)(?P<colon>:)?(?P<stop>\d*)\])?$")


@dataclass(frozen=True)
class KeySource:
    """Where one skillpoint key comes from in a LeRobot dataset.

    Attributes:
        feature: the LeRobot feature (a data column or a video).
        start: first index of the slice of the feature's last axis (None: from 0).
        stop: end of the slice (None: to the end).
    """

    feature: str
    start: int | None = None
    stop: int | None = None

    @classmethod
    def parse(cls, text: str) -> KeySource:
        """``observation.state[0:4]`` -> KeySource("observation.state", 0, 4); ``x[4]`` -> (x, 4, 5)."""
        match = _SOURCE.match(text.strip())
        if match is None:
            raise ConfigError(
                f"cannot read LeRobot key {text!r}; write a feature name, optionally with a slice of its "
                "last axis: observation.state, observation.state[0:4], observation.state[4]"
            )
        start, stop = match["start"], match["stop"]
        if match["colon"] is None and start is not None:  # one index: [4]
            if not start:
                raise ConfigError(f"empty index in LeRobot key {text!r}")
            return cls(match["feature"], int(start), int(start) + 1)
        return cls(match["feature"], int(start) if start else None, int(stop) if stop else None)

    def __str__(self) -> str:
        if self.start is None and self.stop is None:
            return self.feature
        start, stop = ("" if i is None else i for i in (self.start, self.stop))
        return f"{self.feature}[{start}:{stop}]"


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
