"""Min-max normalisation of low-dim observations and actions to [-1, 1], fitted on the data.

Diffusion Policy's choice: ``clip_sample`` clips denoised actions to [-1, 1], which only bounds the
action if the data were mapped onto exactly that range. A dimension that never varies in the data
(``max - min < RANGE_EPS``, e.g. yaw in a pick dataset) is centred but not scaled, so it maps to 0
instead of dividing by ~0, and the map stays exactly invertible.

The statistics live in the checkpoint's ``config.json`` (human-readable), not in the weights file.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import nn

RANGE_EPS = 1e-4
"""Dimensions whose data range is below this are treated as constant (Diffusion Policy's value)."""

Stats = Mapping[str, Mapping[str, Sequence[float] | np.ndarray]]
"""key -> {"min": (D,), "max": (D,)}."""


class MinMaxNormalizer(nn.Module):
    """Per-key, per-dimension affine map ``x -> scale * x + offset`` that sends [min, max] to [-1, 1].

    Args:
        stats: key -> {"min": (D,), "max": (D,)}.
    """

    def __init__(self, stats: Stats) -> None:
        super().__init__()
        self.keys = tuple(stats)
        self._stats = {
            k: {
                "min": np.asarray(v["min"], dtype=np.float64).reshape(-1),
                "max": np.asarray(v["max"], dtype=np.float64).reshape(-1),
            }
            for k, v in stats.items()
        }
        for key, s in self._stats.items():
            lo, hi = s["min"], s["max"]
            if (
                lo.shape != hi.shape
                or not np.all(np.isfinite(lo))
                or not np.all(np.isfinite(hi))
                or np.any(hi < lo)
            ):
                raise ValueError(
                    f"invalid normaliser stats for {key!r}: min {lo.tolist()}, max {hi.tolist()}"
                )
            span = hi - lo
            constant = span < RANGE_EPS
            scale = np.where(constant, 1.0, 2.0 / np.where(constant, 1.0, span))
            offset = np.where(constant, -(lo + hi) / 2.0, -1.0 - scale * lo)
            # Non-persistent: the statistics are saved in config.json, not in model.safetensors.
            self.register_buffer(f"{key}_scale", torch.tensor(scale, dtype=torch.float32), persistent=False)
            self.register_buffer(f"{key}_offset", torch.tensor(offset, dtype=torch.float32), persistent=False)

    def dim(self, key: str) -> int:
        """Size of one key."""
        return int(self._stats[key]["min"].size)

    def normalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        """(..., D) raw -> (..., D) normalised."""
        return x * getattr(self, f"{key}_scale") + getattr(self, f"{key}_offset")

    def unnormalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        """(..., D) normalised -> (..., D) raw."""
        return (x - getattr(self, f"{key}_offset")) / getattr(self, f"{key}_scale")

    def to_dict(self) -> dict[str, dict[str, list[float]]]:
        """The statistics as JSON-ready lists (what `__init__` takes)."""
        return {k: {"min": s["min"].tolist(), "max": s["max"].tolist()} for k, s in self._stats.items()}
