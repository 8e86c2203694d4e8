"""Exponential moving average of a model's weights, with Diffusion Policy's warm-up.

decay(step) = clamp(1 - (1 + step / inv_gamma) ** -power, min_decay, max_decay), and 0 for the first
update (the average starts as a copy). With power 0.75 the average spans ~5 steps after 10 steps,
~30 after 100 and ~100 after 500, so a 500-step run is already well averaged at its end.
"""

from __future__ import annotations

import copy

import torch
from torch import nn


class EMA:
    """An averaged copy of a model, updated after each optimiser step.

    Args:
        model: the model being trained (it is copied; the copy is `averaged`).
        power: warm-up power (Diffusion Policy: 0.75).
        max_decay: upper bound of the decay.
        min_decay: lower bound of the decay.
        inv_gamma: warm-up time scale in steps.
    """

    def __init__(
        self,
        model: nn.Module,
        power: float = 0.75,
        max_decay: float = 0.9999,
        min_decay: float = 0.0,
        inv_gamma: float = 1.0,
    ) -> None:
        self.averaged = copy.deepcopy(model).eval().requires_grad_(False)
        self.power, self.max_decay, self.min_decay, self.inv_gamma = power, max_decay, min_decay, inv_gamma
        self.step = 0

    def decay(self) -> float:
        """The decay the next update uses."""
        step = self.step - 1
        if step <= 0:
            return 0.0
        value = 1.0 - (1.0 + step / self.inv_gamma) ** -self.power
        return max(self.min_decay, min(value, self.max_decay))

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """Move the average towards ``model``'s current weights (buffers are copied)."""
        decay = self.decay()
        averaged = dict(self.averaged.named_parameters())
        for name, param in model.named_parameters():
            if param.requires_grad:
                averaged[name].lerp_(param.detach(), 1.0 - decay)
        averaged_buffers = dict(self.averaged.named_buffers())
        for name, buf in model.named_buffers():
            averaged_buffers[name].copy_(buf)
        self.step += 1
