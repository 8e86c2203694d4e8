"""LeRobotDataset v3.0 in and out: export a demonstration store, read a local dataset for training.

- `skillpoint.data.lerobot.format`: the layout (paths, the format version) and the feature names and
  LeRobot keys (`KeySource`) both directions share;
- `skillpoint.data.lerobot.export`: `export_lerobot`, a `DemoStore` as a dataset;
- `skillpoint.data.lerobot.source`: `open_lerobot` and `LeRobotSource`, a dataset read as skillpoint keys
  through a key map (`parse_key_map`, the CLI's ``--map``).

pyarrow and av (the ``lerobot`` extra) are imported only when a dataset is written or read.
"""

from skillpoint.data.lerobot.export import CODECS, PIX_FMT, VideoCodec, export_lerobot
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
    KeySource,
)
from skillpoint.data.lerobot.source import LeRobotSource, open_lerobot, parse_key_map

__all__ = [
    "CHUNKS_SIZE",
    "CODEBASE_VERSION",
    "CODECS",
    "DATA_FILES_SIZE_IN_MB",
    "DATA_PATH",
    "DIM_NAMES",
    "EPISODES_PATH",
    "IMAGES_PREFIX",
    "INDEX_FEATURES",
    "INFO_PATH",
    "PIX_FMT",
    "STATE_FEATURE",
    "STATE_ORDER",
    "STATS_PATH",
    "TASKS_PATH",
    "VIDEO_FILES_SIZE_IN_MB",
    "VIDEO_PATH",
    "KeySource",
    "LeRobotSource",
    "VideoCodec",
    "export_lerobot",
    "open_lerobot",
    "parse_key_map",
]
