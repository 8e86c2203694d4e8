"""Configs of the Diffusion Policy and of its training run (frozen dataclasses; no torch import).

Each field has a docstring; the resolved configs are saved as JSON beside every checkpoint. The
defaults follow Diffusion Policy (Chi et al. 2023): 2 observation steps, a 16-step horizon of which
8 actions are executed, DDPM with 100 steps (squaredcos_cap_v2, clip_sample) for training and DDIM
with 10 steps on the same betas for sampling, AdamW (weight decay 1e-6) with cosine warm-up, EMA
with power 0.75. Three choices differ, all for the paper's budget of 500 steps on a 2-core CPU: the
learning rate (1e-3, see `TrainConfig.lr`), the image encoder's width (see
`DiffusionPolicyConfig.resnet_width`) and the denoiser's target (clean actions rather than the
noise, see `DiffusionPolicyConfig.prediction_type`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from skillpoint.errors import ConfigError

EncoderName = Literal["resnet18", "efficientnet-lite0", "dinov2-s14", "dino"]
FROZEN_ENCODERS: tuple[str, ...] = ("efficientnet-lite0", "dinov2-s14", "dino")
"""Encoders that never train: their features are computed once per stored frame and cached."""
SamplerName = Literal["ddim", "ddpm"]
BetaSchedule = Literal["squaredcos_cap_v2", "linear", "scaled_linear"]
PredictionType = Literal["epsilon", "sample"]
LrSchedule = Literal["cosine", "constant_with_warmup", "linear"]
Device = Literal["auto", "cpu", "cuda"]
Precision = Literal["auto", "fp32", "bf16"]


def _choice(name: str, value: Any, allowed: Any) -> None:
    options = get_args(allowed)
    if value not in options:
        raise ConfigError(f"{name} must be one of {', '.join(map(repr, options))}; got {value!r}")


def _positive(names: Mapping[str, float]) -> None:
    for name, value in names.items():
        if not (value > 0 and math.isfinite(value)):
            raise ConfigError(f"{name} must be positive, got {value!r}")


def _from_dict(cls: type, data: Mapping[str, Any]) -> Any:
    """Build a config dataclass from JSON data: lists become tuples, unknown fields are an error."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"unknown {cls.__name__} fields {unknown}; valid fields: {', '.join(fields)}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    return cls(**kwargs)


@dataclass(frozen=True)
class DiffusionPolicyConfig:
    """What the policy is: its inputs, network sizes and diffusion schedule."""

    image_keys: tuple[str, ...] = ("wrist", "front", "side")
    """Cameras the policy sees (dataset keys), in token order."""
    lowdim_keys: tuple[str, ...] = ("ee_pose", "ee_pose_rel", "gripper", "wrench")
    """Low-dimensional observation keys (dataset keys), concatenated in this order. ``ee_pose_rel`` is
    the pose relative to where the skill started (written by ``skillpoint collect``): the absolute
    pose says how high the gripper is (when to close), the relative one how far it has come."""
    lowdim_dims: tuple[int, ...] = (4, 4, 1, 6)
    """Size of each low-dim key; `train_policy` resolves it from the data."""
    action_dim: int = 5
    """Action size (dx, dy, dz, dyaw, gripper); resolved from the data."""
    image_shape: tuple[int, int] = (96, 96)
    """(H, W) of the stored images; resolved from the data."""
    n_obs_steps: int = 2
    """Observation frames the policy is conditioned on."""
    horizon: int = 16
    """Actions predicted per chunk."""
    n_action_steps: int = 8
    """Actions executed per chunk before re-planning (from the current step on)."""
    encoder: EncoderName = "efficientnet-lite0"
    """Image encoder. Frozen and pretrained, with their features cached once per stored frame:
    ``efficientnet-lite0`` (the default: ImageNet weights from a package, chosen by measurement,
    docs/SKILLS.md), ``dinov2-s14`` (a DINOv2 ViT-S/14 from the ``dinov2`` extra's package) or ``dino``
    (any DINOv2/DINOv3 through transformers, ``hf`` extra, `dino_model`); or ``resnet18`` (a
    GroupNorm ResNet-18 trained from scratch with the policy)."""
    crop_ratio: float = 0.875
    """Side of the random training crop (centre crop at inference) over the image side: 84x84 of 96x96.
    The trained ``resnet18`` only: a frozen encoder sees the whole image and is augmented by
    `feature_shift` instead."""
    feature_input_size: int = 0
    """Side (pixels) the images are resized to before a pretrained encoder; 0: the encoder's default
    (192 for ``efficientnet-lite0``: a 12x12 map at its stride 16; 224 for ``dinov2-s14``: 16x16)."""
    feature_shift: int = 1
    """Frozen encoders, training only: each camera's feature map is shifted by up to this many cells
    (edges repeated), the same shift for the observation's frames: the cached-feature form of the
    random crop. 0 turns it off."""
    resnet_width: int = 16
    """Channels of the ResNet's first stage (stages have w, 2w, 4w, 8w); torchvision's ResNet-18 is 64,
    16 keeps a training step within 0.5 s on 2 CPU cores."""
    num_keypoints: int = 32
    """Spatial-softmax keypoints per camera (each gives an expected (x, y) on the feature map)."""
    dino_model: str = ""
    """Hugging Face id or local directory of the DINO model (e.g. ``facebook/dinov2-small``)."""
    dino_image_size: int = 224
    """Side the crop is resized to before DINO (a multiple of its patch size)."""
    d_model: int = 256
    """Transformer width."""
    n_layers: int = 4
    """Denoiser blocks."""
    n_heads: int = 4
    """Attention heads (must divide `d_model`)."""
    mlp_ratio: float = 4.0
    """Hidden width of each block's MLP, as a multiple of `d_model`."""
    dropout: float = 0.1
    """Dropout in attention and MLPs."""
    num_train_timesteps: int = 100
    """Diffusion steps of the training (DDPM) schedule."""
    noise_samples: int = 1
    """Noised copies of each action chunk per training sample (each with its own noise and step),
    sharing one observation encoding: a lower-variance loss for little extra cost, since the image
    encoder, not the denoiser, dominates a step."""
    beta_schedule: BetaSchedule = "squaredcos_cap_v2"
    """diffusers beta schedule."""
    prediction_type: PredictionType = "sample"
    """What the denoiser predicts: the clean actions (``sample``) or the noise (``epsilon``, Diffusion
    Policy's choice for long runs). With 10 demonstrations and 500 steps ``sample`` fitted the
    training chunks better and picked more often on held-out seeds (README, Learned skills)."""
    clip_sample: bool = True
    """Clip denoised actions to [-1, 1] (the normalised range) at every sampling step."""
    sampler: SamplerName = "ddim"
    """Inference scheduler on the training betas: ``ddim`` (deterministic) or ``ddpm``."""
    num_inference_steps: int = 10
    """Denoising steps at inference."""

    def __post_init__(self) -> None:
        _choice("encoder", self.encoder, EncoderName)
        _choice("sampler", self.sampler, SamplerName)
        _choice("beta_schedule", self.beta_schedule, BetaSchedule)
        _choice("prediction_type", self.prediction_type, PredictionType)
        if not self.image_keys:
            raise ConfigError("image_keys must name at least one camera, e.g. ('wrist', 'front', 'side')")
        keys = (*self.image_keys, *self.lowdim_keys)
        if len(set(keys)) != len(keys) or "action" in keys:
            raise ConfigError(
                f"image_keys and lowdim_keys must be distinct and must not name 'action'; got {keys}"
            )
        if len(self.lowdim_dims) != len(self.lowdim_keys):
            raise ConfigError(
                f"lowdim_dims {self.lowdim_dims} must give one size per lowdim key {self.lowdim_keys}"
            )
        ints = {
            "action_dim": self.action_dim,
            "n_obs_steps": self.n_obs_steps,
            "horizon": self.horizon,
            "n_action_steps": self.n_action_steps,
            "resnet_width": self.resnet_width,
            "num_keypoints": self.num_keypoints,
            "dino_image_size": self.dino_image_size,
            "d_model": self.d_model,
            "n_layers": self.n_layers,
            "n_heads": self.n_heads,
            "num_train_timesteps": self.num_train_timesteps,
            "noise_samples": self.noise_samples,
            "num_inference_steps": self.num_inference_steps,
        }
        for name, value in {**ints, "lowdim_dims": min(self.lowdim_dims, default=1)}.items():
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        _positive({"mlp_ratio": self.mlp_ratio})
        if self.n_obs_steps > self.horizon or self.n_action_steps > self.horizon - self.n_obs_steps + 1:
            raise ConfigError(
                "need n_obs_steps <= horizon and n_action_steps <= horizon - n_obs_steps + 1; got "
                f"n_obs_steps={self.n_obs_steps}, horizon={self.horizon}, "
                f"n_action_steps={self.n_action_steps}"
            )
        if self.d_model % self.n_heads:
            raise ConfigError(f"n_heads ({self.n_heads}) must divide d_model ({self.d_model})")
        if not 0.0 <= self.dropout < 1.0:
            raise ConfigError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.num_inference_steps > self.num_train_timesteps:
            raise ConfigError(
                f"num_inference_steps ({self.num_inference_steps}) must be <= num_train_timesteps "
                f"({self.num_train_timesteps})"
            )
        if len(self.image_shape) != 2 or min(self.image_shape) < 8:
            raise ConfigError(f"image_shape is an (H, W) pair of at least 8 pixels, got {self.image_shape}")
        if not 0.0 < self.crop_ratio <= 1.0 or min(self.crop_shape) < 8:
            raise ConfigError(
                f"crop_ratio must be in (0, 1] and leave crops of >= 8 pixels, got {self.crop_ratio}"
            )
        if self.feature_input_size < 0 or self.feature_shift < 0:
            raise ConfigError(
                f"feature_input_size and feature_shift must be >= 0, got {self.feature_input_size}, "
                f"{self.feature_shift}"
            )
        if self.encoder == "dino" and not self.dino_model:
            raise ConfigError(
                "encoder='dino' needs dino_model, e.g. 'facebook/dinov2-small' or a local directory"
            )

    @property
    def frozen_encoder(self) -> bool:
        """Whether the image encoder is frozen (its features can be cached)."""
        return self.encoder in FROZEN_ENCODERS

    @property
    def crop_shape(self) -> tuple[int, int]:
        """(H, W) of the crop (the whole image for a frozen encoder)."""
        if self.frozen_encoder:
            return tuple(self.image_shape)
        return (round(self.crop_ratio * self.image_shape[0]), round(self.crop_ratio * self.image_shape[1]))

    @property
    def lowdim_dim(self) -> int:
        """Total size of the concatenated low-dim observation."""
        return sum(self.lowdim_dims)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DiffusionPolicyConfig:
        """Inverse of `to_dict`; unknown fields raise `ConfigError`."""
        return _from_dict(cls, data)


@dataclass(frozen=True)
class TrainConfig:
    """How a policy is trained: the optimisation, logging and checkpointing of one run."""

    policy: DiffusionPolicyConfig = field(default_factory=DiffusionPolicyConfig)
    """The policy to train (its data-dependent fields are resolved from the store)."""
    steps: int = 500
    """Optimisation steps (the paper trains each primitive for 500)."""
    batch_size: int = 64
    """Samples per step."""
    lr: float = 1e-3
    """Peak learning rate of AdamW. Diffusion Policy's 1e-4 is tuned for runs of ~10^5 steps; in the
    paper's 500-step budget it under-fits (toy visual-servo task, 10 demos: final loss 0.09 at 1e-4,
    0.06 at 3e-4, 0.03 at 1e-3), so the default is 1e-3. Use 1e-4 for long runs."""
    weight_decay: float = 1e-6
    """AdamW weight decay."""
    betas: tuple[float, float] = (0.95, 0.999)
    """AdamW betas (Diffusion Policy's)."""
    lr_schedule: LrSchedule = "cosine"
    """diffusers learning-rate schedule (with warm-up)."""
    warmup_steps: int = 50
    """Linear warm-up steps (10 % of the default run)."""
    ema_power: float = 0.75
    """EMA warm-up power: decay = 1 - (1 + step) ** -power."""
    ema_max_decay: float = 0.9999
    """Upper bound of the EMA decay."""
    save_every: int = 250
    """Write a checkpoint every this many steps (and at the end)."""
    keep_last: int = 3
    """Periodic checkpoints kept under ``<out>/checkpoints`` (older ones are deleted)."""
    log_every: int = 10
    """Append a line to ``<out>/metrics.jsonl`` every this many steps."""
    val_fraction: float = 0.0
    """Fraction of episodes held out for a validation loss at each checkpoint (0: train on all)."""
    seed: int = 0
    """Seed of initialisation, batch sampling, crops, noise and dropout."""
    num_threads: int = 0
    """torch intra-op threads (0: one per CPU core)."""
    device: Device = "auto"
    """``cpu``, ``cuda`` or ``auto`` (cuda when available)."""
    precision: Precision = "auto"
    """Training matmuls and convolutions in ``bf16`` (autocast; weights, optimiser and loss stay fp32) or
    ``fp32``. ``auto``: bf16 where the hardware computes it natively (a CPU with AVX512-BF16 or AMX, e.g.
    Sapphire Rapids: ~1.6x faster here; a bf16 GPU), else fp32. Inference always runs in fp32."""
    resume: bool = True
    """Continue from the latest checkpoint in the output directory, when there is one."""

    def __post_init__(self) -> None:
        _choice("lr_schedule", self.lr_schedule, LrSchedule)
        _choice("device", self.device, Device)
        _choice("precision", self.precision, Precision)
        if isinstance(self.policy, Mapping):  # from JSON
            object.__setattr__(self, "policy", DiffusionPolicyConfig.from_dict(self.policy))
        for name in ("steps", "batch_size", "save_every", "keep_last", "log_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if not isinstance(self.warmup_steps, int) or self.warmup_steps < 0:
            raise ConfigError(f"warmup_steps must be a non-negative integer, got {self.warmup_steps!r}")
        if not isinstance(self.num_threads, int) or self.num_threads < 0:
            raise ConfigError(f"num_threads must be >= 0 (0: one per core), got {self.num_threads!r}")
        _positive({"lr": self.lr, "ema_power": self.ema_power})
        if self.weight_decay < 0:
            raise ConfigError(f"weight_decay must be >= 0, got {self.weight_decay}")
        if not all(0.0 <= b < 1.0 for b in self.betas) or len(self.betas) != 2:
            raise ConfigError(f"betas must be two numbers in [0, 1), got {self.betas}")
        if not 0.0 < self.ema_max_decay < 1.0:
            raise ConfigError(f"ema_max_decay must be in (0, 1), got {self.ema_max_decay}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ConfigError(f"val_fraction must be in [0, 1), got {self.val_fraction}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """Inverse of `to_dict`; unknown fields raise `ConfigError`."""
        return _from_dict(cls, data)
