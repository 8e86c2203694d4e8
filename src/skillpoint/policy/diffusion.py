"""The Diffusion Policy: observation encoder + DiT denoiser + DDPM training / DDIM sampling.

API in the lerobot style:

- `forward(batch) -> (loss, metrics)`: the DDPM noise-prediction loss on a training batch.
- `predict_action_chunk(obs, noise=None)`: the executed part of one denoised chunk, (B, n_action_steps, A).
- `select_action(obs)` / `reset()`: one environment step at a time, with an observation queue (the last
  n_obs_steps observations) and an action queue (refilled, i.e. re-planned, every n_action_steps).

Batches (training and `predict_action_chunk`) are dicts of tensors: each image key uint8
(B, T, 3, H, W) RGB channels-first, each low-dim key float32 (B, T, D), T = n_obs_steps, and for
training ``action`` float32 (B, horizon, A). `select_action` takes one raw observation instead:
each image key uint8 (H, W, 3), each low-dim key (D,) (a float for a 1-D key), numpy or torch, or a
`skillpoint.types.Observation`.

Actions are in the env's units (its [-1, 1] action space); internally they are min-max normalised
with statistics fitted on the training data.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import DDIMScheduler, DDPMScheduler
from torch import nn

from skillpoint.data.store import ACTION_KEY
from skillpoint.policy.config import DiffusionPolicyConfig
from skillpoint.policy.denoiser import DiTDenoiser
from skillpoint.policy.encoders import DinoTrunk, ObservationEncoder, build_trunk
from skillpoint.policy.normalizer import MinMaxNormalizer, Stats
from skillpoint.types import Observation

TRUNK_PREFIX = "obs_encoder.trunk."
"""State-dict prefix of the image trunk's weights."""


class DiffusionPolicy(nn.Module):
    """Diffusion Policy with a DiT denoiser.

    Args:
        config: the resolved policy config.
        stats: normaliser statistics, key -> {"min", "max"}, for every low-dim key and ``action``.
        hf_encoder_config: for ``encoder="dino"``, the DINO model's transformers config as a dict:
            the architecture is built from it (weights come from the checkpoint) instead of being
            loaded from `config.dino_model`.
        trunk: an image trunk already built for this config (training builds the frozen one first,
            to fill the feature cache); None: built here.
    """

    def __init__(
        self,
        config: DiffusionPolicyConfig,
        stats: Stats,
        hf_encoder_config: Mapping[str, Any] | None = None,
        trunk: nn.Module | None = None,
    ) -> None:
        super().__init__()
        needed = [*config.lowdim_keys, ACTION_KEY]
        missing = [k for k in needed if k not in stats]
        if missing:
            raise ValueError(f"normaliser stats lack {missing}; they need {needed}")
        self.config = config
        self.normalizer = MinMaxNormalizer({k: stats[k] for k in needed})
        for key, dim in (
            *zip(config.lowdim_keys, config.lowdim_dims, strict=True),
            (ACTION_KEY, config.action_dim),
        ):
            if self.normalizer.dim(key) != dim:
                raise ValueError(
                    f"stats for {key!r} have {self.normalizer.dim(key)} dims, the config says {dim}"
                )
        if trunk is None:
            trunk = build_trunk(config, hf_encoder_config)
        self.obs_encoder = ObservationEncoder(config, self.normalizer, trunk)
        self.denoiser = DiTDenoiser(
            action_dim=config.action_dim,
            horizon=config.horizon,
            n_obs_tokens=self.obs_encoder.n_tokens,
            d_model=config.d_model,
            n_layers=config.n_layers,
            n_heads=config.n_heads,
            mlp_ratio=config.mlp_ratio,
            dropout=config.dropout,
        )
        self.noise_scheduler = DDPMScheduler(
            num_train_timesteps=config.num_train_timesteps,
            beta_schedule=config.beta_schedule,
            prediction_type=config.prediction_type,
            clip_sample=config.clip_sample,
        )
        # A DDPM-trained model samples with DDIM on the same betas (Song et al. 2021).
        sampler_cls = DDIMScheduler if config.sampler == "ddim" else DDPMScheduler
        self.sampler = sampler_cls.from_config(self.noise_scheduler.config)
        self.reset()

    @property
    def hf_encoder_config(self) -> dict[str, Any] | None:
        """The DINO model's transformers config (saved in the checkpoint), or None for the ResNet."""
        trunk = self.obs_encoder.trunk
        return trunk.model.config.to_dict() if isinstance(trunk, DinoTrunk) else None

    @property
    def trunk_identity(self) -> dict[str, Any] | None:
        """What the frozen image trunk is (encoder, weights, input size, layer), or None (trained trunk)."""
        identity = getattr(self.obs_encoder.trunk, "identity", None)
        return dict(identity) if identity is not None else None

    @property
    def packaged_trunk(self) -> bool:
        """Whether the trunk's weights come from an installed package (not stored in checkpoints)."""
        return not isinstance(self.obs_encoder.trunk, DinoTrunk) and self.trunk_identity is not None

    def checkpoint_state_dict(self) -> dict[str, torch.Tensor]:
        """The weights a checkpoint stores: all but a packaged trunk's (loaded from its package)."""
        state = self.state_dict()
        if self.packaged_trunk:
            state = {k: v for k, v in state.items() if not k.startswith(TRUNK_PREFIX)}
        return state

    @property
    def device(self) -> torch.device:
        """Where the weights are."""
        return next(self.parameters()).device

    # ---- training --------------------------------------------------------------------------------

    def forward(self, batch: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """DDPM loss: noise the normalised action chunk at a random step, predict the noise (or actions).

        Args:
            batch: observation keys (B, T, ...) and ``action`` (B, horizon, A).

        Returns:
            (loss, metrics): the scalar MSE and ``{"loss": float}``.
        """
        actions = self.normalizer.normalize(ACTION_KEY, batch[ACTION_KEY].float())  # (B, H, A) in [-1, 1]
        obs = self.obs_encoder(batch)  # (B, M, d)
        n = self.config.noise_samples
        if n > 1:  # n noised copies of each chunk share one observation encoding
            actions = actions.repeat_interleave(n, dim=0)  # (B*n, H, A)
            obs = obs.repeat_interleave(n, dim=0)  # (B*n, M, d)
        b = actions.shape[0]
        noise = torch.randn(actions.shape, device=actions.device)  # (B, H, A)
        k = torch.randint(0, self.config.num_train_timesteps, (b,), device=actions.device)  # (B,)
        noisy = self.noise_scheduler.add_noise(actions, noise, k)  # (B, H, A)
        pred = self.denoiser(noisy, k, obs).float()  # (B, H, A); fp32 under a bf16 autocast too
        target = noise if self.config.prediction_type == "epsilon" else actions
        loss = F.mse_loss(pred, target)
        return loss, {"loss": loss.item()}

    # ---- inference -------------------------------------------------------------------------------

    @torch.inference_mode()
    def sample_chunk(
        self, obs: Mapping[str, torch.Tensor], noise: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Denoise a whole chunk: (B, horizon, A) actions in env units.

        Args:
            obs: observation keys (B, T, ...), as in a training batch.
            noise: (B, horizon, A) initial noise; drawn from the global RNG when None. With the DDIM
                sampler the result is a deterministic function of the weights, obs and noise.
        """
        cfg = self.config
        tokens = self.obs_encoder(obs)  # (B, M, d)
        b = tokens.shape[0]
        shape = (b, cfg.horizon, cfg.action_dim)
        x = torch.randn(shape, device=tokens.device) if noise is None else noise.to(tokens.device).float()
        if tuple(x.shape) != shape:
            raise ValueError(f"noise must be {shape}, got {tuple(x.shape)}")
        self.sampler.set_timesteps(cfg.num_inference_steps)
        for k in self.sampler.timesteps:
            pred = self.denoiser(x, k.expand(b).to(tokens.device), tokens)  # (B, H, A)
            x = self.sampler.step(pred, k, x).prev_sample  # (B, H, A)
        return self.normalizer.unnormalize(ACTION_KEY, x)

    @torch.inference_mode()
    def predict_action_chunk(
        self, obs: Mapping[str, torch.Tensor], noise: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The actions to execute from the current step: (B, n_action_steps, A) in env units.

        The chunk's first n_obs_steps - 1 actions belong to past frames and are skipped (Diffusion Policy).
        """
        start = self.config.n_obs_steps - 1
        return self.sample_chunk(obs, noise)[:, start : start + self.config.n_action_steps]

    def reset(self) -> None:
        """Forget the queued observations and actions; call at the start of every episode."""
        self._obs_queue: deque[dict[str, torch.Tensor]] = deque(maxlen=self.config.n_obs_steps)
        self._action_queue: deque[np.ndarray] = deque()

    @torch.inference_mode()
    def select_action(self, obs: Mapping[str, Any] | Observation) -> np.ndarray:
        """The action for this environment step: (A,) float32 in env units.

        Re-plans (one `predict_action_chunk`) when the action queue is empty, i.e. every
        n_action_steps calls. At the first call after `reset` the observation queue is filled with
        copies of the first observation. Call ``policy.eval()`` first (`skillpoint.policy.load_policy` does).

        Args:
            obs: one observation: image keys uint8 (H, W, 3), low-dim keys (D,) or float; numpy or torch.
                A `skillpoint.types.Observation` is read as its images plus ``ee_pose``, ``gripper``
                and ``wrench``. Keys the policy does not use are ignored.
        """
        self._obs_queue.append(self._one_step(obs))
        while len(self._obs_queue) < self.config.n_obs_steps:
            self._obs_queue.appendleft(self._obs_queue[0])
        if not self._action_queue:
            lacking = sorted({k for o in self._obs_queue for k in self.config.image_keys if k not in o})
            if lacking:
                raise KeyError(
                    f"observation lacks the {lacking} camera images this prediction reads; a robot "
                    "must carry the policy's cameras whenever images_needed_next() says so"
                )
            batch = {k: torch.stack([o[k] for o in self._obs_queue])[None] for k in self._obs_queue[0]}
            chunk = self.predict_action_chunk(batch)[0]  # (n_action_steps, A)
            self._action_queue.extend(chunk.float().cpu().numpy())
        return self._action_queue.popleft()

    def images_needed_next(self) -> bool:
        """Whether the images of the next `select_action` call feed a prediction.

        A chunk is predicted from the last ``n_obs_steps`` observations when the action queue runs
        dry, so the next observation's images are read only when fewer than ``n_obs_steps`` actions
        are queued; at the other steps a robot need not render or read them
        (`skillpoint.robot.Robot.select_cameras`), and the observation may lack them.
        """
        return len(getattr(self, "_action_queue", ())) < self.config.n_obs_steps

    def _one_step(self, obs: Mapping[str, Any] | Observation) -> dict[str, torch.Tensor]:
        """One raw observation -> image keys (3, H, W) uint8 and low-dim keys (D,) float32 on the device.

        An image key the observation lacks is left out (`images_needed_next` says when one may be).
        """
        if isinstance(obs, Observation):
            obs = {**obs.images, "ee_pose": obs.ee_pose, "gripper": obs.gripper, "wrench": obs.wrench}
        cfg, device = self.config, self.device
        missing = [k for k in cfg.lowdim_keys if k not in obs]
        if missing:
            raise KeyError(
                f"observation lacks {missing}; the policy needs {[*cfg.image_keys, *cfg.lowdim_keys]}"
            )
        step = {}
        for key in (k for k in cfg.image_keys if k in obs):
            image = torch.as_tensor(np.asarray(obs[key]))
            if image.dtype != torch.uint8 or image.shape != (*cfg.image_shape, 3):
                raise ValueError(
                    f"image {key!r} must be uint8 {(*cfg.image_shape, 3)} (H, W, RGB), "
                    f"got {image.dtype} {tuple(image.shape)}"
                )
            step[key] = image.permute(2, 0, 1).to(device)  # (3, H, W)
        for key, dim in zip(cfg.lowdim_keys, cfg.lowdim_dims, strict=True):
            value = torch.as_tensor(np.asarray(obs[key], dtype=np.float32)).reshape(-1)
            if value.numel() != dim:
                raise ValueError(f"{key!r} must have {dim} values, got {value.numel()}")
            step[key] = value.to(device)  # (D,)
        return step
