"""Training the ``learned`` pointer: render labelled scenes, cache frozen features, fit the head.

The whole recipe (`train_pointer`):

1. Render ``scenes`` scenes of every task (`skillpoint.pointer.scenes`, seeds from 0): their object,
   goal and current images with the ground-truth pixels and visible masks.
2. The vocabulary is every part and place name of those tasks, in first-seen order.
3. Each image goes once through the frozen trunk (`skillpoint.perception.learned_pointer.PatchFeatures`);
   its two feature maps are kept in memory as float16. Only the head trains, so a step costs the
   head's forward and backward alone.
4. Labels per image and name: *asked* (the name is asked on this kind of image), *present* (it has a
   ground-truth pixel there) and the *target*: the ground-truth pixel moved into its visible mask by
   at least ``margin_px`` (`target_pixel`). A shaft's true pixel is its tip, the top row of its mask;
   a point aimed there is outside the mask half the time, so the head learns the point just inside.
5. Loss per asked name: the cross-entropy of the head's softmax over the cells against a Gaussian
   of ``sigma_cells`` around the target (present names), plus the binary cross-entropy of the
   presence logit against *present* (`skillpoint.perception.learned_pointer.presence_logit`).
   AdamW with a cosine decay, batches drawn with replacement from a seeded generator.
6. Every ``log_every`` steps a line goes to ``metrics.jsonl``: the losses, and on the validation
   scenes (the last ``val_fraction`` of each task's seeds) the median distance from the peak to the
   target and the presence accuracy. The checkpoint is written at the end
   (`skillpoint.perception.learned_pointer.save_learned_pointer`).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage

from skillpoint.perception.learned_pointer import (
    METRICS_NAME,
    LearnedPointerConfig,
    PatchFeatures,
    build_head,
    cell_to_pixel,
    fuse,
    pixel_to_cell,
    presence_logit,
    refine_peak,
    save_learned_pointer,
)
from skillpoint.pointer.config import PointerTrainConfig
from skillpoint.pointer.scenes import LabelledImage, LabelledScene, render_scenes
from skillpoint.policy.pretrained import build_pretrained_trunk

log = logging.getLogger(__name__)

REFERENCE_WIDTH_PX = 512
"""Pixel sizes in configs and metrics are given for a 512-px-wide image (about 1 mm per pixel)."""
HIDDEN_LEFT_BIAS = 0.5
"""A hidden point's label goes to the visible pixel of least ``distance + 0.5 * (u - u_true)``: the
left flank unless the right one is three times nearer (`target_pixel`)."""


def target_pixel(
    point: tuple[float, float], mask: np.ndarray | None, margin_px: float
) -> tuple[float, float]:
    """Where the head is taught to point for a name: its true pixel, moved into its visible mask.

    - The pixel stays where it is when it lies at least ``margin_px`` inside the mask (or as deep
      as the mask allows, for a sliver).
    - On the mask but nearer its edge (a shaft's tip is the top row of its mask), it moves to the
      nearest mask pixel that deep.
    - Hidden (a held part's top behind the fingers), it moves to the nearest mask pixel that deep
      with the left preferred (`HIDDEN_LEFT_BIAS`): a part seen on both sides of the fingers gets
      one label, not the left flank in one image and the right in the next, which the head would
      average onto the fingers.
    - With no visible mask at all it stays.

    Args:
        point: the ground-truth pixel (u, v).
        mask: (H, W) bool visible mask, or None.
        margin_px: depth inside the mask, pixels of this image.
    """
    if mask is None or not mask.any():
        return point
    depth = ndimage.distance_transform_edt(mask)  # (H, W) distance to the nearest pixel outside
    inner = depth >= min(margin_px, float(depth.max()))
    h, w = mask.shape
    col, row = round(point[0]), round(point[1])
    on_image = 0 <= row < h and 0 <= col < w
    if on_image and inner[row, col]:
        return point
    rows, cols = np.nonzero(inner)
    du, dv = cols - point[0], rows - point[1]
    cost = np.hypot(du, dv)
    if not (on_image and mask[row, col]):
        cost = cost + HIDDEN_LEFT_BIAS * du
    k = int(np.argmin(cost))
    return float(cols[k]), float(rows[k])


def vocabulary(scenes: Sequence[LabelledScene]) -> tuple[str, ...]:
    """Every part and place name of the scenes, in first-seen order (parts of a scene first)."""
    names: dict[str, None] = {}
    for scene in scenes:
        names.update(dict.fromkeys((*scene.objects, *scene.locations)))
    return tuple(names)


@dataclass
class Examples:
    """Cached features and labels of a set of images.

    Attributes:
        coarse: (N, C16, g/2, g/2) float16 stride-16 features.
        fine: (N, C8, g, g) float16 stride-8 features, or None.
        asked: (N, K) bool: the name is asked on this image.
        present: (N, K) bool: it has a ground-truth pixel there.
        target: (N, K, 2) float32 target position (x, y) in heatmap cells (where present).
        width: (N,) the images' widths, px.
    """

    coarse: torch.Tensor
    fine: torch.Tensor | None
    asked: torch.Tensor
    present: torch.Tensor
    target: torch.Tensor
    width: torch.Tensor

    def __len__(self) -> int:
        return int(self.asked.shape[0])

    def batch(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(features (B, C, g, g) float32, asked, present, target) of the images ``index``."""
        fine = None if self.fine is None else self.fine[index]
        return fuse(self.coarse[index], fine), self.asked[index], self.present[index], self.target[index]


def make_labels(
    images: Sequence[LabelledImage], names: Sequence[str], grid: int, margin_px: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(asked (N, K), present (N, K), target (N, K, 2) in cells) of every image (module docstring, 4)."""
    index = {n: i for i, n in enumerate(names)}
    n, k = len(images), len(names)
    asked = torch.zeros(n, k, dtype=torch.bool)
    present = torch.zeros(n, k, dtype=torch.bool)
    target = torch.zeros(n, k, 2)
    for i, item in enumerate(images):
        h, w = item.image.shape[:2]
        for name in item.names:
            if name not in index:
                continue
            asked[i, index[name]] = True
            if name in item.points:
                uv = target_pixel(item.points[name], item.masks.get(name), margin_px * w / REFERENCE_WIDTH_PX)
                target[i, index[name]] = torch.tensor(pixel_to_cell(*uv, grid, w, h))
                present[i, index[name]] = True
    return asked, present, target


def make_examples(
    images: Sequence[LabelledImage],
    features: PatchFeatures,
    names: Sequence[str],
    margin_px: float,
    batch_size: int = 16,
) -> Examples:
    """Run every image through the frozen trunk once (float16 maps) and compute its labels."""
    asked, present, target = make_labels(images, names, features.config.grid, margin_px)
    coarse, fine = [], []
    for start in range(0, len(images), batch_size):
        chunk = [item.image for item in images[start : start + batch_size]]
        c, f = features(features.resize(chunk))
        coarse.append(c.half())
        if f is not None:
            fine.append(f.half())
    width = torch.tensor([item.image.shape[1] for item in images], dtype=torch.float32)
    return Examples(torch.cat(coarse), torch.cat(fine) if fine else None, asked, present, target, width)


def gaussian_targets(target: torch.Tensor, grid: int, sigma: float) -> torch.Tensor:
    """(B, K, 2) cell positions -> (B, K, g, g) Gaussian distributions over the cells (each sums to 1)."""
    cells = torch.arange(grid, dtype=torch.float32)
    dx = cells.view(1, 1, 1, grid) - target[..., 0, None, None]  # (B, K, 1, g)
    dy = cells.view(1, 1, grid, 1) - target[..., 1, None, None]  # (B, K, g, 1)
    logits = -(dx**2 + dy**2) / (2 * sigma**2)  # (B, K, g, g)
    return logits.flatten(2).softmax(-1).view_as(logits)


def pointer_loss(
    logits: torch.Tensor,
    asked: torch.Tensor,
    present: torch.Tensor,
    target: torch.Tensor,
    sigma: float,
    presence_weight: float,
) -> tuple[torch.Tensor, dict[str, float]]:
    """The loss of a batch (module docstring, step 5) and its parts.

    Args:
        logits: (B, K, g, g) the head's output.
        asked: (B, K) bool.
        present: (B, K) bool.
        target: (B, K, 2) target cell positions.
        sigma: Gaussian std, cells.
        presence_weight: weight of the presence term.
    """
    log_probs = logits.flatten(2).log_softmax(-1)  # (B, K, g*g)
    wanted = gaussian_targets(target, logits.shape[-1], sigma).flatten(2)  # (B, K, g*g)
    where = asked & present
    ce = -(wanted * log_probs).sum(-1)  # (B, K)
    ce = (ce * where).sum() / where.sum().clamp(min=1)
    bce = F.binary_cross_entropy_with_logits(presence_logit(logits), present.float(), reduction="none")
    bce = (bce * asked).sum() / asked.sum().clamp(min=1)
    loss = ce + presence_weight * bce
    return loss, {"loss": loss.item(), "location_ce": ce.item(), "presence_bce": bce.item()}


@torch.no_grad()
def validate(head: torch.nn.Module, examples: Examples, grid: int, threshold: float) -> dict[str, float]:
    """Median and p90 peak-to-target distance (px of a 512-px image) and presence accuracy."""
    head.eval()
    errors, right, total = [], 0, 0
    for start in range(0, len(examples), 64):
        index = torch.arange(start, min(start + 64, len(examples)))
        feats, asked, present, target = examples.batch(index)
        logits = head(feats)
        log_probs = logits.flatten(2).log_softmax(-1).view_as(logits).numpy()
        says = (torch.sigmoid(presence_logit(logits)) >= threshold) & asked
        right += int(((says == present) & asked).sum())
        total += int(asked.sum())
        for b, k in zip(*np.nonzero((asked & present).numpy()), strict=True):
            scale = REFERENCE_WIDTH_PX / float(examples.width[index[b]])
            x, y = refine_peak(log_probs[b, k])
            errors.append(math.hypot(x - float(target[b, k, 0]), y - float(target[b, k, 1])) * scale)
    head.train()
    cell_px = REFERENCE_WIDTH_PX / grid  # a cell, px of a 512-px image
    errors_px = np.asarray(errors) * cell_px if errors else np.zeros(1)
    return {
        "val_median_px": round(float(np.median(errors_px)), 2),
        "val_p90_px": round(float(np.percentile(errors_px, 90)), 2),
        "val_presence_acc": round(right / max(total, 1), 4),
    }


def fit_head(
    config: PointerTrainConfig,
    pointer: LearnedPointerConfig,
    channels: int,
    train: Examples,
    val: Examples | None,
    metrics_path: Path,
    say: Callable[[str], None],
) -> tuple[torch.nn.Module, dict[str, Any]]:
    """Step 5 and 6 of the recipe: the training loop on cached features; (the head, the last metrics)."""
    torch.manual_seed(config.seed)
    head = build_head(channels, pointer)
    optimiser = torch.optim.AdamW(head.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimiser, lambda s: 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(s / config.steps, 1.0)))
    )
    batches = torch.Generator().manual_seed(config.seed)
    metrics_path.write_text("", encoding="utf-8")
    start = time.perf_counter()
    line: dict[str, Any] = {}
    for step in range(1, config.steps + 1):
        index = torch.randint(len(train), (config.batch_size,), generator=batches)
        feats, asked, present, target = train.batch(index)  # (B, C, g, g), (B, K) x2, (B, K, 2)
        loss, parts = pointer_loss(
            head(feats), asked, present, target, config.sigma_cells, config.presence_weight
        )
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        schedule.step()
        if step % config.log_every == 0 or step == config.steps:
            line = {
                "step": step,
                **parts,
                "lr": schedule.get_last_lr()[0],
                "elapsed_s": time.perf_counter() - start,
            }
            if val is not None:
                line |= validate(head, val, pointer.grid, pointer.threshold)
            with metrics_path.open("a", encoding="utf-8") as f:
                f.write(
                    json.dumps({k: round(v, 5) if isinstance(v, float) else v for k, v in line.items()})
                    + "\n"
                )
            say(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in line.items()))
    return head.eval(), line


@dataclass(frozen=True)
class TrainedPointer:
    """What `train_pointer` did.

    Attributes:
        directory: the checkpoint.
        names: its vocabulary.
        images: training images (validation images apart).
        timings_s: seconds spent rendering, computing features and training.
        final: the last ``metrics.jsonl`` line.
    """

    directory: Path
    names: tuple[str, ...]
    images: int
    timings_s: dict[str, float] = field(default_factory=dict)
    final: dict[str, Any] = field(default_factory=dict)


def _split(
    scenes: Sequence[LabelledScene], fraction: float
) -> tuple[list[LabelledImage], list[LabelledImage]]:
    """(training images, validation images): the last ``fraction`` of each task's scenes validate."""
    train, val = [], []
    tasks = dict.fromkeys(s.task for s in scenes)
    for task in tasks:
        mine = [s for s in scenes if s.task == task]
        n_val = int(len(mine) * fraction)
        for i, scene in enumerate(mine):
            (val if i >= len(mine) - n_val else train).extend(scene.images())
    return train, val


def train_pointer(
    config: PointerTrainConfig, out: str | Path, progress: Callable[[str], None] | None = None
) -> TrainedPointer:
    """Render, cache, train and save a learned pointer (the recipe in the module docstring).

    Args:
        config: what to train.
        out: the checkpoint directory (``config.json``, ``model.safetensors``, ``metrics.jsonl``).
        progress: called with a line of progress now and then (the CLI prints it).

    Returns:
        Where it went, its vocabulary and what it took.
    """
    say = progress or (lambda line: log.info("%s", line))
    start = time.perf_counter()
    scenes = list(render_scenes(config.scene_set(), workers=config.workers))
    render_s = time.perf_counter() - start
    say(f"rendered {len(scenes)} scenes in {render_s:.0f} s")
    return train_on_scenes(config, scenes, out, progress=say, render_s=render_s)


def train_on_scenes(
    config: PointerTrainConfig,
    scenes: Sequence[LabelledScene],
    out: str | Path,
    progress: Callable[[str], None] | None = None,
    render_s: float = 0.0,
) -> TrainedPointer:
    """Steps 2-6 of the recipe on scenes already rendered (`train_pointer` renders them first)."""
    say = progress or (lambda line: log.info("%s", line))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {"render_s": render_s}
    names = vocabulary(scenes)
    pointer = config.pointer_config(names)
    train_images, val_images = _split(scenes, config.val_fraction)
    say(f"{len(train_images)} training, {len(val_images)} validation images; vocabulary: {', '.join(names)}")

    start = time.perf_counter()
    if config.num_threads:
        torch.set_num_threads(config.num_threads)
    features = PatchFeatures(build_pretrained_trunk(config.encoder, config.input_size), pointer)
    train = make_examples(train_images, features, names, config.margin_px)
    val = make_examples(val_images, features, names, config.margin_px) if val_images else None
    timings["features_s"] = time.perf_counter() - start
    say(f"features of {len(train) + (len(val) if val else 0)} images in {timings['features_s']:.0f} s")

    start = time.perf_counter()
    head, line = fit_head(config, pointer, features.channels, train, val, out / METRICS_NAME, say)
    timings["train_s"] = time.perf_counter() - start

    extra = {
        "train": config.to_dict(),
        "images": {"train": len(train), "val": len(val) if val else 0},
        "timings_s": {k: round(v, 1) for k, v in timings.items()},
        "final": line,
    }
    save_learned_pointer(out, pointer, head, features.identity, extra=extra)
    return TrainedPointer(out, names, len(train), timings, line)


__all__ = [
    "PointerTrainConfig",
    "TrainedPointer",
    "cell_to_pixel",
    "fit_head",
    "gaussian_targets",
    "make_examples",
    "make_labels",
    "pointer_loss",
    "target_pixel",
    "train_on_scenes",
    "train_pointer",
    "vocabulary",
]
