"""The LeRobotDataset v3.0 layout and feature names that export and import share.

The layout is LeRobot's codebase v3.0, as written by huggingface/lerobot
(``src/lerobot/datasets/utils.py`` path templates and ``create_empty_dataset_info``,
``dataset_metadata.py`` episode rows, ``video_utils.py`` video ``info``,
``compute_stats.py`` statistics, ``v30/convert_dataset_v21_to_v30.py``)::

    <dir>/meta/info.json                            codebase_version, fps, counts, path templates, features
    <dir>/meta/stats.json                           per feature: min, max, mean, std, count
    <dir>/meta/tasks.parquet                        task_index, with the task string as the pandas index
    <dir>/meta/episodes/chunk-000/file-000.parquet  one row per episode: tasks, length, frame range,
                                                    each camera's file and time span, stats/<feature>/<stat>
    <dir>/data/chunk-000/file-000.parquet           one row per frame: observation.state, action, timestamp,
                                                    frame_index, episode_index, index, task_index
    <dir>/videos/observation.images.<camera>/chunk-000/file-000.mp4    every episode of one camera, in order

Features: each camera is ``observation.images.<camera>``, the low-dimensional observation keys are
concatenated into one ``observation.state`` (in `STATE_ORDER`, each dimension named by `DIM_NAMES`),
and ``action``. A LeRobot key (`KeySource`) is a feature name, optionally with a slice of its last
axis: ``observation.state[0:4]``, ``observation.state[4:]`` or one index ``observation.state[4]``; an
export records its key map in these terms, and a reader's map is written in them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from skillpoint.errors import ConfigError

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
