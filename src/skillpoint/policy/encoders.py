"""Observation encoders: camera images and low-dim state -> conditioning tokens for the denoiser.

Images go through one trunk shared by all cameras (three views x two frames are one conv batch,
and every weight sees three times the data, which matters with 10 demonstrations), then through
per-camera spatial-softmax keypoints (Levine et al. 2016, robomimic, Diffusion Policy): each keypoint
is the softmax-weighted mean (x, y) of a learned heat map on the feature map. Keypoints keep *where*
things are, which is what a policy that corrects a few cm of start-pose error needs; global average
pooling throws it away. Each camera's keypoints are projected to one token per frame, and the
low-dim state to one more token per frame.

Trunks (all map uint8 images to a feature map; `build_trunk` picks one by the config's encoder):

- `ResNet18GN`: ResNet-18's layout (stem, BasicBlocks [2, 2, 2, 2], strides 1-2-2-2) with GroupNorm
  (no batch statistics, so EMA weights and tiny batches behave), trained from scratch, with a
  configurable width (16 by default; 64 is torchvision's) so that it fits a 2-core CPU.
- frozen, pretrained weights from an installed package (`skillpoint.policy.pretrained`):
  EfficientNet-Lite0 and a DINOv2 ViT-S/14;
- `DinoTrunk`: a frozen DINOv2/DINOv3 ViT from transformers (``hf`` extra); its patch tokens
  are the feature map.

A frozen trunk's features do not change in training, so they are computed once per stored frame
(`skillpoint.policy.features`) and the batch carries them as ``features.<camera>`` instead of the
images; at inference the same trunk runs on the live images. Cached features replace the random crop
with a random shift of the feature map (`DiffusionPolicyConfig.feature_shift`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from skillpoint.errors import ConfigError, import_optional
from skillpoint.policy.config import DiffusionPolicyConfig
from skillpoint.policy.normalizer import MinMaxNormalizer
from skillpoint.policy.pretrained import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    PRETRAINED_ENCODERS,
    build_pretrained_trunk,
)

FEATURES_PREFIX = "features."
"""Batch key prefix of a camera's precomputed feature map: ``features.wrist`` is (B, T, C, h, w)."""


def group_norm(channels: int) -> nn.GroupNorm:
    """GroupNorm with 16 channels per group (Diffusion Policy's BatchNorm replacement)."""
    return nn.GroupNorm(max(1, channels // 16), channels)


class BasicBlock(nn.Module):
    """ResNet basic block: two 3x3 convs and a residual (a 1x1 projection when the shape changes)."""

    def __init__(self, c_in: int, c_out: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.norm1 = group_norm(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.norm2 = group_norm(c_out)
        self.shortcut = nn.Identity()
        if stride != 1 or c_in != c_out:
            self.shortcut = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), group_norm(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, c_in, H, W) -> (N, c_out, H / stride, W / stride)."""
        y = F.relu(self.norm1(self.conv1(x)))
        y = self.norm2(self.conv2(y))
        return F.relu(y + self.shortcut(x))


class ResNet18GN(nn.Module):
    """ResNet-18 convolutional trunk with GroupNorm; images in [-1, 1] -> feature map at stride 32.

    Args:
        width: channels of the first stage; the stages have (w, 2w, 4w, 8w).
    """

    def __init__(self, width: int = 16) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, width, 7, 2, 3, bias=False), group_norm(width), nn.ReLU(), nn.MaxPool2d(3, 2, 1)
        )
        blocks, c_in = [], width
        for stage, c_out in enumerate((width, 2 * width, 4 * width, 8 * width)):
            blocks += [BasicBlock(c_in, c_out, 1 if stage == 0 else 2), BasicBlock(c_out, c_out, 1)]
            c_in = c_out
        self.blocks = nn.Sequential(*blocks)
        self.out_channels = 8 * width
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        for block in self.blocks:  # zero-init the last norm of each residual branch (Goyal et al. 2017)
            nn.init.zeros_(block.norm2.weight)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) uint8 -> (N, 8w, ceil(H / 32), ceil(W / 32)) float."""
        x = images.float().div_(127.5).sub_(1.0)  # (N, 3, H, W) in [-1, 1]
        x = x.contiguous(memory_format=torch.channels_last)  # ~1.4x faster convs on CPU (oneDNN)
        return self.blocks(self.stem(x))


class DinoTrunk(nn.Module):
    """A frozen DINOv2 / DINOv3 ViT; its patch tokens, laid out on their grid, are the feature map.

    Args:
        model: a transformers ``Dinov2Model`` or ``DINOv3ViTModel`` (any ViT whose last hidden state
            ends with the patch tokens in raster order).
        image_size: side the input is resized to (a multiple of the patch size).
    """

    def __init__(self, model: nn.Module, image_size: int) -> None:
        super().__init__()
        patch = int(model.config.patch_size)
        if image_size % patch:
            raise ConfigError(f"dino_image_size {image_size} must be a multiple of the patch size {patch}")
        self.model = model.eval().requires_grad_(False)
        self.image_size = image_size
        self.side = image_size // patch
        self.out_channels = int(model.config.hidden_size)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    @property
    def identity(self) -> dict[str, Any]:
        """Encoder, a hash of the backbone's current weights, input size and layer (the cache's key)."""
        digest = hashlib.sha256()
        for name, tensor in sorted(self.model.state_dict().items()):
            digest.update(name.encode())
            digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
        config = self.model.config
        source = getattr(config, "_name_or_path", "") or config.model_type
        return {
            "encoder": "dino",
            "weights": f"{source}:sha256={digest.hexdigest()[:16]}",
            "input_size": self.image_size,
            "layer": "last hidden state, patch tokens",
        }

    def train(self, mode: bool = True) -> DinoTrunk:
        """The backbone stays in eval mode (frozen, no dropout) whatever the policy's mode."""
        super().train(mode)
        self.model.eval()
        return self

    @torch.no_grad()
    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) uint8 -> (N, D, g, g) with g = image_size / patch."""
        x = images.float() / 255.0  # (N, 3, H, W) in [0, 1]
        x = F.interpolate(x, size=(self.image_size, self.image_size), mode="bilinear", align_corners=False)
        x = (x - self.mean) / self.std
        tokens = self.model(pixel_values=x).last_hidden_state  # (N, 1 + registers + g*g, D)
        g = self.side
        patches = tokens[:, -g * g :]  # (N, g*g, D)
        n, _, d = patches.shape
        return patches.transpose(1, 2).reshape(n, d, g, g)  # (N, D, g, g)

    def grid(self) -> tuple[int, int]:
        """(h, w) of the feature map."""
        return self.side, self.side


def build_dino(name_or_path: str, hf_config: Mapping[str, Any] | None = None) -> nn.Module:
    """A DINO model from a Hugging Face id / directory, or (weights to be loaded later) from its config dict.

    Raises:
        MissingExtraError: transformers is not installed (``pip install 'skillpoint[hf]'``).
        ConfigError: the model cannot be loaded.
    """
    transformers = import_optional("transformers", "hf")
    if hf_config is not None:
        config = transformers.AutoConfig.for_model(**dict(hf_config))
        return transformers.AutoModel.from_config(config)
    try:
        return transformers.AutoModel.from_pretrained(name_or_path)
    except (OSError, ValueError) as exc:
        raise ConfigError(
            f"cannot load DINO model {name_or_path!r}: {exc}. Give a local directory, or a Hugging Face id "
            "whose weights are in your cache (facebook/dinov2-small; DINOv3 models are gated)"
        ) from exc


def build_trunk(
    config: DiffusionPolicyConfig, hf_encoder_config: Mapping[str, Any] | None = None
) -> nn.Module:
    """The image trunk the config names (the frozen ones with their weights loaded).

    Args:
        config: the policy config.
        hf_encoder_config: for ``encoder="dino"``, the DINO model's transformers config (the weights
            then come from a checkpoint) instead of loading `config.dino_model`.

    Raises:
        MissingExtraError: the encoder's package is not installed (names the extra).
    """
    if config.encoder == "resnet18":
        return ResNet18GN(config.resnet_width)
    if config.encoder in PRETRAINED_ENCODERS:
        return build_pretrained_trunk(config.encoder, config.feature_input_size)
    return DinoTrunk(build_dino(config.dino_model, hf_encoder_config), config.dino_image_size)


def shift_features(features: torch.Tensor, max_shift: int) -> torch.Tensor:
    """Random shifts of feature maps (edges repeated), one per sample and camera, shared over time.

    Args:
        features: (B, T, n_cam, C, h, w).
        max_shift: largest shift in cells, each axis.

    Returns:
        (B, T, n_cam, C, h, w), each (sample, camera) map moved by its own (dy, dx) in
        [-max_shift, max_shift]^2.
    """
    if max_shift <= 0:
        return features
    b, t, n, c, h, w = features.shape
    s = max_shift
    padded = F.pad(features.reshape(b * t * n, c, h, w), (s, s, s, s), mode="replicate")
    padded = padded.reshape(b, t, n, c, h + 2 * s, w + 2 * s)
    offsets = torch.randint(0, 2 * s + 1, (b, n, 2)).tolist()
    out = torch.empty_like(features)
    for i in range(b):
        for j in range(n):
            y, x = offsets[i][j]
            out[i, :, j] = padded[i, :, j, :, y : y + h, x : x + w]  # (T, C, h, w)
    return out


class SpatialKeypoints(nn.Module):
    """Per-camera spatial softmax: K learned heat maps per camera -> K expected (x, y) in [-1, 1].

    Args:
        n_cameras: cameras (each has its own keypoint heads).
        channels: channels of the feature map.
        n_keypoints: keypoints per camera.
    """

    def __init__(self, n_cameras: int, channels: int, n_keypoints: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.randn(n_cameras, n_keypoints, channels) / channels**0.5)
        self.bias = nn.Parameter(torch.zeros(n_cameras, n_keypoints))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """(B, n_cam, C, h, w) -> (B, n_cam, K, 2) keypoint (x, y), x to the right, y down."""
        b, n, c, h, w = features.shape
        with torch.autocast(features.device.type, enabled=False):  # positions want fp32, also under bf16
            flat = features.float().reshape(b, n, c, h * w)  # (B, n_cam, C, h*w)
            logits = torch.einsum("bncp,nkc->bnkp", flat, self.weight) + self.bias[None, :, :, None]
            attn = logits.softmax(dim=-1)  # (B, n_cam, K, h*w)
            ys = torch.linspace(-1.0, 1.0, h, device=features.device)
            xs = torch.linspace(-1.0, 1.0, w, device=features.device)
            grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")  # (h, w) each
            grid = torch.stack([grid_x.reshape(-1), grid_y.reshape(-1)], dim=-1)  # (h*w, 2)
            return attn @ grid  # (B, n_cam, K, 2)


class ObservationEncoder(nn.Module):
    """Images + low-dim state of ``n_obs_steps`` frames -> conditioning tokens.

    The batch is a dict: each image key uint8 (B, T, 3, H, W), each low-dim key float (B, T, D), with
    T = n_obs_steps. The output has T * (n_cameras + 1) tokens: per frame one per camera, then one of
    the low-dim state.

    Args:
        config: the policy config.
        normalizer: min-max normaliser holding each low-dim key.
        trunk: the image trunk (`ResNet18GN` or `DinoTrunk`).
    """

    def __init__(self, config: DiffusionPolicyConfig, normalizer: MinMaxNormalizer, trunk: nn.Module) -> None:
        super().__init__()
        self.config = config
        self.normalizer = normalizer
        self.trunk = trunk
        n_cam, k, d = len(config.image_keys), config.num_keypoints, config.d_model
        self.keypoints = SpatialKeypoints(n_cam, trunk.out_channels, k)
        self.camera_proj = nn.Parameter(torch.randn(n_cam, 2 * k, d) / (2 * k) ** 0.5)  # per-camera Linear
        self.camera_bias = nn.Parameter(torch.zeros(n_cam, d))
        self.lowdim_proj = nn.Linear(config.lowdim_dim, d) if config.lowdim_keys else None
        self.n_tokens = config.n_obs_steps * (n_cam + (1 if config.lowdim_keys else 0))

    def crop(self, images: torch.Tensor) -> torch.Tensor:
        """(B, T, n_cam, 3, H, W) -> (B, T, n_cam, 3, ch, cw): random in training, centred otherwise.

        A training crop is drawn per sample and camera and shared by the T frames, so that frame-to-frame
        motion is not confused with crop jitter.
        """
        ch, cw = self.config.crop_shape
        b, t, n, c, h, w = images.shape
        if (ch, cw) == (h, w):
            return images
        if not self.training:
            top, left = (h - ch) // 2, (w - cw) // 2
            return images[..., top : top + ch, left : left + cw]
        tops = torch.randint(0, h - ch + 1, (b, n)).tolist()
        lefts = torch.randint(0, w - cw + 1, (b, n)).tolist()
        out = images.new_empty((b, t, n, c, ch, cw))
        for i in range(b):
            for j in range(n):
                y, x = tops[i][j], lefts[i][j]
                out[i, :, j] = images[i, :, j, :, y : y + ch, x : x + cw]  # (T, 3, ch, cw)
        return out

    def image_features(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The cameras' feature maps: (B, T, n_cam, C, h, w).

        Precomputed ``features.<camera>`` keys are used when the batch has them (a frozen trunk's
        cache), else the trunk runs on the images.
        """
        cfg = self.config
        cached = [FEATURES_PREFIX + k for k in cfg.image_keys]
        if all(k in batch for k in cached):
            features = torch.stack([batch[k].float() for k in cached], dim=2)  # (B, T, n_cam, C, h, w)
        else:
            images = torch.stack([batch[k] for k in cfg.image_keys], dim=2)  # (B, T, n_cam, 3, H, W) uint8
            if images.shape[-2:] != torch.Size(cfg.image_shape):
                raise ValueError(
                    f"images are {tuple(images.shape[-2:])} but the policy was trained on {cfg.image_shape}"
                )
            images = self.crop(images)  # (B, T, n_cam, 3, ch, cw)
            b, t, n = images.shape[:3]
            features = self.trunk(images.flatten(0, 2))  # (B*T*n_cam, C, h, w)
            features = features.reshape(b, t, n, *features.shape[1:])  # (B, T, n_cam, C, h, w)
        if self.training and cfg.frozen_encoder:
            features = shift_features(features, cfg.feature_shift)
        return features

    def forward(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Observation dict -> (B, T * (n_cam + 1), d_model) tokens."""
        cfg = self.config
        features = self.image_features(batch)  # (B, T, n_cam, C, h, w)
        b, t, n = features.shape[:3]
        features = features.flatten(0, 1)  # (B*T, n_cam, C, h, w)
        points = self.keypoints(features).flatten(2)  # (B*T, n_cam, 2K)
        tokens = torch.einsum("bnk,nkd->bnd", points, self.camera_proj) + self.camera_bias  # (B*T, n_cam, d)
        tokens = tokens.reshape(b, t, n, -1)  # (B, T, n_cam, d)
        if self.lowdim_proj is not None:
            state = torch.cat(
                [self.normalizer.normalize(k, batch[k].float()) for k in cfg.lowdim_keys], dim=-1
            )  # (B, T, lowdim_dim)
            tokens = torch.cat([tokens, self.lowdim_proj(state)[:, :, None]], dim=2)  # (B, T, n_cam + 1, d)
        return tokens.flatten(1, 2)  # (B, T * (n_cam + 1), d)
