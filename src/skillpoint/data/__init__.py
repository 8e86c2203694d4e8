"""Demonstrations: the zarr store (numpy + zarr only) and, in `skillpoint.data.dataset`, the torch dataset.

`skillpoint.data.store` is what the collection code writes through; `skillpoint.data.dataset` (which
imports torch) reads a store as training sequences.
"""

from skillpoint.data.store import IMAGE_KEYS, LOWDIM_KEYS, DemoStore, EpisodeWriter

__all__ = ["IMAGE_KEYS", "LOWDIM_KEYS", "DemoStore", "EpisodeWriter"]
