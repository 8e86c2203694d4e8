"""Demonstrations: the zarr store (numpy + zarr only), LeRobot datasets, and the torch dataset.

`skillpoint.data.store` is what the collection code writes through; `skillpoint.data.lerobot` writes
a store as a LeRobotDataset v3.0 and reads one back (pyarrow and av, the ``lerobot`` extra, imported
when called); `skillpoint.data.dataset` (which imports torch) reads either as training sequences.
"""

from skillpoint.data.lerobot import export_lerobot, open_lerobot, parse_key_map
from skillpoint.data.store import IMAGE_KEYS, LOWDIM_KEYS, DemoStore, EpisodeWriter

__all__ = [
    "IMAGE_KEYS",
    "LOWDIM_KEYS",
    "DemoStore",
    "EpisodeWriter",
    "export_lerobot",
    "open_lerobot",
    "parse_key_map",
]
