"""Export a demonstration store as a LeRobotDataset v3.0 directory (`export_lerobot`).

The files are those of `skillpoint.data.lerobot.format`, checked by hand against lerobot 0.4.4 (not a
dependency): its ``LeRobotDataset`` loads an export (metadata, frames, ``delta_timestamps`` with
padding). `export_lerobot` names what a LeRobot policy reads: each camera
``observation.images.<camera>``, the low-dimensional observation keys concatenated into one
``observation.state`` (``ee_pose``, ``ee_pose_rel``, ``gripper``, ``wrench``, then any other key by
name; ``names`` labels every dimension), and ``action``. ``info.json["skillpoint"]["key_map"]`` records
the way back, e.g. ``{"observation.state[0:4]": "ee_pose", "observation.images.wrist": "wrist",
"action": "action"}``, so training on an exported dataset needs no map.

The writer's steps, in the order it writes: the per-frame columns (`_frame_columns`), one video per
camera, ``data/`` (`_frames_table`), ``meta/episodes/`` (`_episode_rows`), ``meta/tasks.parquet``,
``meta/stats.json`` and ``meta/info.json`` (`_info`), all into a directory beside the target that is
moved into place when complete.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from skillpoint.data.lerobot.format import (
    CHUNKS_SIZE,
    CODEBASE_VERSION,
    DATA_FILES_SIZE_IN_MB,
    DATA_PATH,
    DIM_NAMES,
    EPISODES_PATH,
    IMAGES_PREFIX,
    INDEX_FEATURES,
    INFO_PATH,
    STATE_FEATURE,
    STATE_ORDER,
    STATS_PATH,
    TASKS_PATH,
    VIDEO_FILES_SIZE_IN_MB,
    VIDEO_PATH,
)
from skillpoint.data.store import ACTION_KEY, DemoStore
from skillpoint.errors import ConfigError, DatasetError, import_optional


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
    """Write every file of the dataset under ``root``.

    In this order: the videos, ``data/``, ``meta/episodes/``, ``meta/tasks.parquet``,
    ``meta/stats.json``, ``meta/info.json``.
    """
    pa = import_optional("pyarrow", "lerobot")
    pq = import_optional("pyarrow.parquet", "lerobot")
    fps = int(store.control_hz)
    cameras, state_keys = _split_keys(store)
    columns, names, key_map = _frame_columns(store, state_keys, fps)  # (T, ...) each
    features: dict[str, dict[str, Any]] = {
        key: {"dtype": "float32", "shape": [columns[key].shape[1]], "names": names[key]} for key in names
    }

    # videos/: one mp4 per camera, every episode in order, frame i at i / fps seconds.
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

    # data/, meta/episodes/, meta/tasks.parquet, meta/stats.json, meta/info.json
    data = _frames_table(pa, columns, names, features)
    _write_parquet(pq, data, root / DATA_PATH.format(chunk_index=0, file_index=0))
    rows, histograms = _episode_rows(store, task, columns, images)
    _write_parquet(pq, pa.Table.from_pylist(rows), root / EPISODES_PATH.format(chunk_index=0, file_index=0))
    _write_parquet(pq, _tasks_table(pa, task), root / TASKS_PATH)
    stats = {k: _vector_stats(v) for k, v in columns.items()}
    stats.update({k: _image_stats(sum(h), store.n_steps) for k, h in histograms.items()})
    _write_json(root / STATS_PATH, stats)
    _write_json(root / INFO_PATH, _info(store, robot_type, features, key_map, has_videos=bool(images)))


def _split_keys(store: DemoStore) -> tuple[list[str], list[str]]:
    """The store's cameras, and its low-dim keys in ``observation.state`` order (`STATE_ORDER`, then by name).

    Raises:
        DatasetError: a low-dim key or the action is not numeric.
    """
    cameras = [k for k in store.cameras if k in store.keys]
    state_keys = sorted(
        (k for k in store.keys if k not in cameras and k != ACTION_KEY),
        key=lambda k: (STATE_ORDER.index(k) if k in STATE_ORDER else len(STATE_ORDER), k),
    )
    for key in (*state_keys, ACTION_KEY):
        if store.dtype(key).kind not in "biuf":
            raise DatasetError(f"{key!r} is {store.dtype(key)}; LeRobot features hold numbers")
    return cameras, state_keys


def _frame_columns(
    store: DemoStore, state_keys: Sequence[str], fps: int
) -> tuple[dict[str, np.ndarray], dict[str, list[str]], dict[str, str]]:
    """The per-frame columns: (T, D) float32 vectors, then LeRobot's bookkeeping columns (T,).

    Returns:
        columns: feature -> values (``observation.state``, ``action``, then `INDEX_FEATURES`).
        names: vector feature -> the name of each of its dimensions.
        key_map: ``{LeRobot key: skillpoint key}`` of the vectors (the cameras' entries follow).
    """
    n_frames, lengths = store.n_steps, store.episode_lengths
    starts = store.episode_ends - lengths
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
    return columns, names, key_map


def _frames_table(
    pa: Any,
    columns: Mapping[str, np.ndarray],
    names: Mapping[str, list[str]],
    features: Mapping[str, Mapping[str, Any]],
) -> Any:
    """data/: one row per frame, with the ``huggingface`` schema metadata of the features."""
    data = pa.table({k: _arrow_column(pa, columns[k]) for k in (*names, *INDEX_FEATURES)})
    return data.replace_schema_metadata({"huggingface": json.dumps(_hf_features(features))})


def _episode_rows(
    store: DemoStore, task: str, columns: Mapping[str, np.ndarray], images: Mapping[str, np.ndarray]
) -> tuple[list[dict[str, Any]], dict[str, list[np.ndarray]]]:
    """meta/episodes/: one row per episode, with its statistics flattened as stats/<feature>/<stat>.

    Returns:
        The rows, and each camera feature's per-episode (3, 256) pixel histograms (for stats.json).
    """
    fps = int(store.control_hz)
    lengths = store.episode_lengths
    starts = store.episode_ends - lengths
    rows: list[dict[str, Any]] = []
    histograms: dict[str, list[np.ndarray]] = {}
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
    return rows, histograms


def _tasks_table(pa: Any, task: str) -> Any:
    """meta/tasks.parquet: LeRobot reads it with pandas, the task string as the index."""
    tasks = pa.table({"task_index": pa.array([0], pa.int64()), "task": pa.array([task], pa.string())})
    return tasks.replace_schema_metadata({"pandas": json.dumps(_pandas_task_index(pa))})


def _info(
    store: DemoStore,
    robot_type: str,
    features: Mapping[str, Mapping[str, Any]],
    key_map: Mapping[str, str],
    *,
    has_videos: bool,
) -> dict[str, Any]:
    """meta/info.json: the format, counts, path templates, features, and skillpoint's way back."""
    return {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": store.n_episodes,
        "total_frames": store.n_steps,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": int(store.control_hz),
        "splits": {"train": f"0:{store.n_episodes}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if has_videos else None,
        "features": dict(features),
        "skillpoint": {
            "key_map": dict(key_map),
            "store_attrs": store.attrs,
            "episode_seeds": store.episode_seeds.tolist(),
        },
    }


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
