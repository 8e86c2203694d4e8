"""The ``learned`` pointer: a heatmap per name on frozen pretrained patch features, closed-vocabulary.

A user with a fixed cell and no GPU has a few names to find (three gears, a spacer ring, three
shafts, the table spots) and a simulator that labels every pixel for free. This pointer is trained
on those labels (`skillpoint.pointer.train`) and runs on the CPU:

1. **Features.** Each image is resized (area-averaged, antialiased) to ``input_size`` and fed to a
   frozen trunk whose weights come from an installed package (`skillpoint.policy.pretrained`; the
   default EfficientNet-Lite0). Its stride-16 map (112 channels) says *what* is where; with
   ``fine_block`` set, the output of that earlier block (EfficientNet-Lite0's block 4: stride 8, 40
   channels) says *where* more finely. The stride-16 map is upsampled 2x and the two are
   concatenated: ``(C, input_size / 8, input_size / 8)``.
2. **Head.** A 1x1 conv, two 3x3 convs (GroupNorm, GELU) and a 1x1 conv give one logit map per name
   of the vocabulary: ``(K, h, w)``.
3. **Where.** Per name, a softmax over the ``h * w`` cells is the heatmap. Its peak cell is refined
   to a sub-cell position by a parabola through the log-probabilities of the peak and its two
   neighbours on each axis (`refine_peak`: exact when the heatmap is the Gaussian it was trained
   to be), and mapped to original-image pixels (`cell_to_pixel`).
4. **Whether.** The name's confidence is ``sigmoid(logmeanexp(logits))``: the softmax ignores the
   logits' level, so the level is free to say whether the name is in the image at all (trained
   against the names absent from an image). Below ``threshold`` the name is reported missing, as
   a VLM pointer reports what it cannot find.

Closed vocabulary: a name the pointer was not trained on is reported missing, and its call record
says so (``not in the trained vocabulary``); it is never guessed from a similar name. Each image
gives one `skillpoint.types.ModelCall` (backend ``learned``) whose response is JSON: per asked name
the pixel and confidence, or why it is missing.

A checkpoint is a directory like a skill's: ``config.json`` (this module's `LearnedPointerConfig`,
the trunk's identity, the training settings), ``model.safetensors`` (the head only: the trunk's
weights load from their package, and a checkpoint whose recorded trunk differs from the installed
one is refused) and ``metrics.jsonl``. torch is imported only when a pointer is built, so
``skillpoint.perception`` stays free of it.
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from skillpoint.checkpoint_files import CONFIG_NAME, WEIGHTS_NAME, write_checkpoint_files
from skillpoint.errors import CheckpointError, ConfigError
from skillpoint.perception.pointing import ImagePoints, point_images
from skillpoint.types import IMAGE_NAMES, ImageName, ModelCall, PointingResult, SceneImages

if TYPE_CHECKING:
    import torch
    from torch import nn

CHECKPOINT_FORMAT = "skillpoint.learned_pointer"
CHECKPOINT_VERSION = 1
METRICS_NAME = "metrics.jsonl"
BACKEND = "learned"
LABEL = "learned pointer (closed vocabulary)"
"""How tables name this Stage 1."""
NOT_TRAINED = "not in the trained vocabulary"

TrunkBuilder = Callable[[str, int], "nn.Module"]
"""(encoder, input size) -> the frozen trunk (`skillpoint.policy.pretrained.build_pretrained_trunk`)."""


@dataclass(frozen=True)
class LearnedPointerConfig:
    """What a learned pointer is: its vocabulary, features, head and missing threshold.

    Attributes:
        names: the closed vocabulary, in head-channel order (parts and places of the tasks trained on).
        encoder: the frozen trunk (`skillpoint.policy.pretrained.PRETRAINED_ENCODERS`).
        input_size: side (px) every image is resized to before the trunk. 256 (a 16 x 16 map at
            stride 16, 32 x 32 at stride 8) is the benches' scene size. Measured on the 2-core CPU
            (`benchmarks/pointer_speed.py`, 2 threads): three new images 215 ms, a loop iteration
            (object and goal images cached) 67 ms.
        fine_block: also read this trunk block's output (EfficientNet-Lite0 block 4: stride 8, 40
            channels) for finer positions; None: the stride-16 map alone.
        hidden: channels of the head.
        threshold: a name whose confidence is below this is reported missing.
    """

    names: tuple[str, ...]
    encoder: str = "efficientnet-lite0"
    input_size: int = 256
    fine_block: int | None = 4
    hidden: int = 64
    threshold: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(self.names))
        if (
            not self.names
            or len(set(self.names)) != len(self.names)
            or any(not n.strip() for n in self.names)
        ):
            raise ConfigError(f"the vocabulary must be non-empty, unique names, got {list(self.names)}")
        if self.input_size < 32 or self.input_size % 16:
            raise ConfigError(f"input_size must be a multiple of 16 >= 32, got {self.input_size}")
        if self.hidden < 8 or self.hidden % 8:
            raise ConfigError(f"hidden must be a multiple of 8 (GroupNorm groups), got {self.hidden}")
        if not 0.0 < self.threshold < 1.0:
            raise ConfigError(f"threshold must be in (0, 1), got {self.threshold}")

    @property
    def stride(self) -> int:
        """Input pixels per heatmap cell."""
        return 16 if self.fine_block is None else 8

    @property
    def grid(self) -> int:
        """Cells per side of the heatmap."""
        return self.input_size // self.stride

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {**asdict(self), "names": list(self.names)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LearnedPointerConfig:
        """The inverse of `to_dict`."""
        return cls(**{**data, "names": tuple(data["names"])})


# --- the network: frozen features, the head, one forward -----------------------------------------


class PatchFeatures:
    """A frozen trunk's patch features at the heatmap's resolution (see the module docstring, 1).

    Args:
        trunk: the frozen trunk (its ``identity``; its ``blocks`` when ``fine_block`` is set).
        config: the pointer's config.
    """

    def __init__(self, trunk: nn.Module, config: LearnedPointerConfig) -> None:
        self.trunk = trunk
        self.config = config
        self.identity = dict(getattr(trunk, "identity", {}))
        if not self.identity:
            raise ConfigError("the learned pointer needs a frozen pretrained trunk with an identity")
        self._fine: list[torch.Tensor] = []
        self._lock = threading.Lock()  # the hook's slot is shared: one forward at a time
        if config.fine_block is not None:
            blocks = getattr(trunk, "blocks", None)
            if blocks is None or not 0 <= config.fine_block < len(blocks):
                raise ConfigError(f"trunk {config.encoder} has no block {config.fine_block} to read")
            blocks[config.fine_block].register_forward_hook(lambda _m, _i, out: self._fine.append(out))
            self.identity["fine_block"] = f"blocks[{config.fine_block}]"
        import torch

        coarse, fine = self(torch.zeros(1, 3, config.input_size, config.input_size, dtype=torch.uint8))
        self.channels = coarse.shape[1] + (0 if fine is None else fine.shape[1])
        """Channels of `fuse`'s output."""

    def resize(self, images: Sequence[np.ndarray]) -> torch.Tensor:
        """(H, W, 3) uint8 images -> (N, 3, S, S) uint8 at the input size (antialiased area resize)."""
        import torch
        import torch.nn.functional as F

        size = self.config.input_size
        out = []
        for image in images:
            x = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float()  # (1, 3, H, W)
            if x.shape[-2:] != (size, size):
                x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
            out.append(x.round_().clamp_(0, 255).to(torch.uint8))
        return torch.cat(out)  # (N, 3, S, S)

    def __call__(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(N, 3, S, S) uint8 -> the stride-16 map (N, C16, S/16, S/16) and the fine map (N, C8, S/8, S/8)."""
        import torch

        with self._lock, torch.no_grad():
            self._fine.clear()
            coarse = self.trunk(pixels)
            fine = self._fine[-1] if self.config.fine_block is not None else None
            self._fine.clear()
        return coarse, fine


def fuse(coarse: torch.Tensor, fine: torch.Tensor | None) -> torch.Tensor:
    """The head's input: the stride-16 map upsampled onto the fine map, concatenated (N, C, h, w)."""
    import torch
    import torch.nn.functional as F

    if fine is None:
        return coarse.float()
    up = F.interpolate(coarse.float(), size=fine.shape[-2:], mode="bilinear", align_corners=False)
    return torch.cat([up, fine.float()], dim=1)  # (N, C16 + C8, h, w)


def build_head(in_channels: int, config: LearnedPointerConfig) -> nn.Module:
    """The pointing head: features (N, C, h, w) -> one logit map per name (N, K, h, w)."""
    from torch import nn

    hidden = config.hidden
    return nn.Sequential(
        nn.Conv2d(in_channels, hidden, 1),  # mix the trunk's channels
        nn.GroupNorm(8, hidden),
        nn.GELU(),
        nn.Conv2d(hidden, hidden, 3, padding=1),  # look at the neighbourhood: a part spans 2-6 cells
        nn.GroupNorm(8, hidden),
        nn.GELU(),
        nn.Conv2d(hidden, hidden, 3, padding=1),
        nn.GroupNorm(8, hidden),
        nn.GELU(),
        nn.Conv2d(hidden, len(config.names), 1),  # (N, K, h, w)
    )


def presence_logit(logits: torch.Tensor) -> torch.Tensor:
    """(N, K, h, w) logits -> (N, K): ``logmeanexp`` over the cells, the name's presence logit."""
    h, w = logits.shape[-2:]
    return logits.flatten(2).logsumexp(-1) - math.log(h * w)


# --- from a heatmap to a pixel (pure) -------------------------------------------------------------


def refine_peak(log_probs: np.ndarray) -> tuple[float, float]:
    """The sub-cell peak (x, y) of one (h, w) log-heatmap, in cell units (cell centres at integers).

    The argmax cell, moved on each axis by the vertex of the parabola through the log-probabilities
    of the cell and its two neighbours (clamped to half a cell). A Gaussian is a parabola in log
    space, so this is exact for the Gaussian heatmaps the head is trained to give. At the border the
    peak stays at the cell centre on that axis.
    """
    h, w = log_probs.shape
    row, col = np.unravel_index(int(np.argmax(log_probs)), (h, w))

    def offset(a: float, b: float, c: float) -> float:
        curvature = a - 2.0 * b + c
        if not np.isfinite(curvature) or curvature >= 0.0:  # not a peak along this axis
            return 0.0
        return float(np.clip(0.5 * (a - c) / curvature, -0.5, 0.5))

    dx = offset(*log_probs[row, col - 1 : col + 2]) if 0 < col < w - 1 else 0.0
    dy = offset(*log_probs[row - 1 : row + 2, col]) if 0 < row < h - 1 else 0.0
    return float(col) + dx, float(row) + dy


def cell_to_pixel(x: float, y: float, grid: int, width: int, height: int) -> tuple[float, float]:
    """A heatmap position (cell units) -> (u, v) in pixels of a ``width`` x ``height`` image.

    Cell ``j`` of a ``grid``-cell map spans image columns ``[j, j + 1) * width / grid`` (the resize and
    the trunk's strides keep pixel areas), so its centre is at ``(j + 0.5) * width / grid - 0.5``.
    """
    return (x + 0.5) * width / grid - 0.5, (y + 0.5) * height / grid - 0.5


def pixel_to_cell(u: float, v: float, grid: int, width: int, height: int) -> tuple[float, float]:
    """The inverse of `cell_to_pixel`."""
    return (u + 0.5) * grid / width - 0.5, (v + 0.5) * grid / height - 0.5


# --- the pointer ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Heatmaps:
    """What the network says about one image.

    Attributes:
        log_probs: (K, h, w) per-name log-softmax over the cells.
        confidence: (K,) per-name presence probability.
    """

    log_probs: np.ndarray
    confidence: np.ndarray


CACHE_SIZE = 8
"""Images whose heatmaps a `LearnedPointer` keeps (`LearnedPointer.heatmaps`)."""


def _image_key(image: np.ndarray) -> bytes:
    """A digest of an image's shape, dtype and pixels."""
    digest = hashlib.blake2b(digest_size=16)
    digest.update(f"{image.shape}{image.dtype}".encode())
    digest.update(np.ascontiguousarray(image).data)
    return digest.digest()


class LearnedPointer:
    """Stage 1 from pixels: the trained heatmap head on frozen patch features (module docstring).

    Args:
        config: the pointer's config.
        features: the frozen trunk's features (`PatchFeatures`).
        head: the trained head (`build_head`), in eval mode.
        source: what the pointer is called in call records (its checkpoint directory).
    """

    name = BACKEND

    def __init__(
        self, config: LearnedPointerConfig, features: PatchFeatures, head: nn.Module, source: str = ""
    ) -> None:
        self.config = config
        self.features = features
        self.head = head.eval()
        self.source = source or "learned"
        self._index = {n: i for i, n in enumerate(config.names)}
        self._cache: OrderedDict[bytes, Heatmaps] = OrderedDict()
        self._cache_lock = threading.Lock()

    def with_threshold(self, threshold: float) -> LearnedPointer:
        """The same network with another missing threshold."""
        config = LearnedPointerConfig.from_dict({**self.config.to_dict(), "threshold": threshold})
        return LearnedPointer(config, self.features, self.head, self.source)

    def heatmaps(self, images: Sequence[np.ndarray]) -> list[Heatmaps]:
        """The heatmaps of every name on each image; only the images not seen lately are run.

        The object and goal images of a task are the same at every iteration of the loop, so the
        last `CACHE_SIZE` images' heatmaps are kept, keyed by a digest of their pixels (shape and
        bytes): an iteration then runs the trunk on its current image alone. The answer is the same
        with or without the cache (a test checks it).
        """
        keys = [_image_key(image) for image in images]
        with self._cache_lock:
            out: list[Heatmaps | None] = [self._cache.get(k) for k in keys]
        todo = [i for i, maps in enumerate(out) if maps is None]
        if todo:
            for i, maps in zip(todo, self._run([images[i] for i in todo]), strict=True):
                out[i] = maps
            with self._cache_lock:
                for i in todo:
                    self._cache[keys[i]] = out[i]
                    self._cache.move_to_end(keys[i])
                while len(self._cache) > CACHE_SIZE:
                    self._cache.popitem(last=False)
        return [maps for maps in out if maps is not None]

    def _run(self, images: Sequence[np.ndarray]) -> list[Heatmaps]:
        """The network on each image alone.

        One at a time, not as a batch: a CPU convolution sums in another order for another batch
        size, so batching would make an image's points depend on which images came with it (and
        a cached image's on whether it was cached). Measured on the 2-core CPU (1 thread, busy):
        three images one at a time 305 ms, as one batch 337 ms.
        """
        import torch

        out = []
        for image in images:
            pixels = self.features.resize([image])  # (1, 3, S, S)
            with torch.no_grad():
                logits = self.head(fuse(*self.features(pixels)))[0]  # (K, h, w)
                log_probs = logits.flatten(1).log_softmax(-1).view_as(logits)
                confidence = torch.sigmoid(presence_logit(logits[None]))[0]  # (K,)
            out.append(Heatmaps(log_probs.numpy(), confidence.numpy()))
        return out

    def find(self, image: np.ndarray, names: Sequence[str], maps: Heatmaps) -> tuple[ImagePoints, str]:
        """The pixels found for ``names`` on one image, and the JSON record of why each is or is not."""
        height, width = image.shape[:2]
        found: dict[str, list[tuple[float, float]]] = {}
        record: dict[str, dict[str, Any]] = {}
        for name in names:
            k = self._index.get(name)
            if k is None:
                record[name] = {"missing": NOT_TRAINED}
                continue
            confidence = float(maps.confidence[k])
            if confidence < self.config.threshold:
                record[name] = {
                    "missing": f"confidence {confidence:.3f} below the threshold {self.config.threshold:g}",
                    "confidence": round(confidence, 4),
                }
                continue
            u, v = cell_to_pixel(*refine_peak(maps.log_probs[k]), self.config.grid, width, height)
            found[name] = [(u, v)]
            record[name] = {"point": [round(u, 2), round(v, 2)], "confidence": round(confidence, 4)}
        return ImagePoints(found=found), json.dumps(record)

    def point(self, images: SceneImages, objects: Sequence[str], locations: Sequence[str]) -> PointingResult:
        """Points for the asked names (see `skillpoint.perception.Pointer`); unknown names are missing."""
        start = time.perf_counter()
        maps = dict(zip(IMAGE_NAMES, self.heatmaps([images.images[n] for n in IMAGE_NAMES]), strict=True))
        latency = (time.perf_counter() - start) / len(IMAGE_NAMES)
        calls: dict[ImageName, ModelCall] = {}

        def point_image(image: ImageName, pixels: np.ndarray, names: tuple[str, ...]) -> ImagePoints:
            found, record = self.find(pixels, names, maps[image])
            calls[image] = ModelCall(BACKEND, self.source, f"{image}: {', '.join(names)}", record, latency)
            return found

        result = point_images(images, objects, locations, point_image, max_workers=1)
        return PointingResult(
            points=result.points, missing=result.missing, calls=tuple(calls[n] for n in IMAGE_NAMES)
        )


# --- checkpoints ----------------------------------------------------------------------------------


def save_learned_pointer(
    directory: str | Path,
    config: LearnedPointerConfig,
    head: nn.Module,
    trunk_identity: Mapping[str, Any],
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``config.json`` and ``model.safetensors`` (temporary names first, then renamed).

    Args:
        directory: created if needed.
        config: the pointer's config.
        head: the trained head (only its weights are written; the trunk loads from its package).
        trunk_identity: `PatchFeatures.identity` of the trunk it was trained on.
        extra: JSON-ready data kept under ``"extra"`` (the training settings, the data, timings).

    Returns:
        The directory.
    """
    tensors = {k: v.detach().cpu().contiguous() for k, v in head.state_dict().items()}
    meta = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "pointer": config.to_dict(),
        "trunk": dict(trunk_identity),
        "extra": dict(extra or {}),
    }
    return write_checkpoint_files(directory, tensors, meta, CHECKPOINT_FORMAT)


def read_learned_pointer_config(directory: str | Path) -> dict[str, Any]:
    """The checked ``config.json`` of a learned-pointer checkpoint.

    Raises:
        CheckpointError: missing files, unreadable JSON, another format or version.
    """
    root = Path(directory)
    path = root / CONFIG_NAME
    if not path.is_file() or not (root / WEIGHTS_NAME).is_file():
        raise CheckpointError(
            f"no learned pointer at {root} (expected {CONFIG_NAME} and {WEIGHTS_NAME}); train one with: "
            f"skillpoint pointer train --tasks gear-3 --out {root}"
        )
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path} is not valid JSON ({exc}); the checkpoint is corrupt") from None
    if not isinstance(meta, dict) or meta.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not a learned-pointer checkpoint (format {CHECKPOINT_FORMAT})")
    if meta.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{root} is learned-pointer version {meta.get('version')}; this skillpoint reads version "
            f"{CHECKPOINT_VERSION}: retrain it"
        )
    if not isinstance(meta.get("pointer"), dict) or not isinstance(meta.get("trunk"), dict):
        raise CheckpointError(f"{path} lacks 'pointer' or 'trunk'; the checkpoint is corrupt")
    return meta


def load_learned_pointer(
    directory: str | Path, build_trunk: TrunkBuilder, threshold: float | None = None
) -> LearnedPointer:
    """Load a learned pointer, its trunk built from the installed package and checked against it.

    Args:
        directory: the checkpoint (``config.json`` + ``model.safetensors``).
        build_trunk: builds the frozen trunk (`skillpoint.policy.pretrained.build_pretrained_trunk`).
        threshold: the missing threshold (None: the checkpoint's).

    Raises:
        CheckpointError: a missing or corrupt checkpoint, weights that do not fit its config, or a
            trunk other than the one it was trained on.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    root = Path(directory)
    meta = read_learned_pointer_config(root)
    try:
        config = LearnedPointerConfig.from_dict(meta["pointer"])
        if threshold is not None:
            config = LearnedPointerConfig.from_dict({**config.to_dict(), "threshold": threshold})
    except (TypeError, KeyError, ValueError) as exc:
        raise CheckpointError(f"{root / CONFIG_NAME} holds an invalid pointer config: {exc}") from None
    features = PatchFeatures(build_trunk(config.encoder, config.input_size), config)
    if features.identity != meta["trunk"]:
        raise CheckpointError(
            f"{root} was trained on the frozen trunk {meta['trunk']}, but this installation builds "
            f"{features.identity}; install the package version it names, or retrain the pointer"
        )
    try:
        tensors = load_file(str(root / WEIGHTS_NAME))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(
            f"{root / WEIGHTS_NAME} cannot be read ({exc}); the checkpoint is corrupt"
        ) from None
    import torch

    with torch.random.fork_rng(devices=[]):  # building the head draws weights: keep the caller's RNG
        head = build_head(features.channels, config)
    expected = head.state_dict()
    if set(expected) != set(tensors) or any(expected[k].shape != tensors[k].shape for k in expected):
        raise CheckpointError(
            f"{root / WEIGHTS_NAME} does not fit its config (vocabulary of {len(config.names)} names, "
            f"hidden {config.hidden}); the checkpoint is corrupt"
        )
    head.load_state_dict(tensors)
    return LearnedPointer(config, features, head, source=str(root))
