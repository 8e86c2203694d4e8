"""The noise-prediction network: a Diffusion Transformer over the action chunk.

One architecture, read top to bottom. The ``horizon`` noisy actions are tokens. Each block

1. self-attends over the action tokens, modulated by adaLN-Zero (DiT, Peebles & Xie 2023),
2. cross-attends to the observation tokens (camera keypoint tokens and low-dim state tokens),
3. runs an MLP, modulated by adaLN-Zero.

The adaLN conditioning vector is the diffusion-step embedding plus the mean observation token, so
every block knows how noisy its input is and roughly what it sees; the cross-attention lets each
action token read the particular camera / frame it needs (PixArt-alpha's split: a global vector
through adaLN, a set of tokens through cross-attention). adaLN-Zero initialises every residual
branch, and the output layer, to zero: the untrained network predicts zero noise and each block
starts as the identity, which DiT found to train fastest.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """(B, N, d) with per-sample (B, d) shift and scale."""
    return x * (1 + scale[:, None]) + shift[:, None]


class SinusoidalEmbedding(nn.Module):
    """Diffusion step k -> (d,) sin/cos features at geometric frequencies (Transformer / DDPM)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        half = dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / half)  # (d/2,)
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, k: torch.Tensor) -> torch.Tensor:
        """(B,) integer or float steps -> (B, d)."""
        angles = k.float()[:, None] * self.freqs[None]  # (B, d/2)
        return torch.cat([angles.sin(), angles.cos()], dim=-1)  # (B, d)


class Attention(nn.Module):
    """Multi-head attention of queries x over context (self-attention when the context is x)."""

    def __init__(self, d_model: int, n_heads: int, dropout: float) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.q = nn.Linear(d_model, d_model)
        self.kv = nn.Linear(d_model, 2 * d_model)
        self.proj = nn.Linear(d_model, d_model)
        self.dropout = dropout
        self.resid_dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """(B, N, d) queries, (B, M, d) context -> (B, N, d)."""
        b, n, d = x.shape
        m, h = context.shape[1], self.n_heads
        q = self.q(x).view(b, n, h, d // h).transpose(1, 2)  # (B, h, N, d/h)
        k, v = self.kv(context).split(d, dim=-1)  # (B, M, d) each
        k = k.view(b, m, h, d // h).transpose(1, 2)  # (B, h, M, d/h)
        v = v.view(b, m, h, d // h).transpose(1, 2)  # (B, h, M, d/h)
        y = F.scaled_dot_product_attention(
            q, k, v, dropout_p=self.dropout if self.training else 0.0
        )  # (B, h, N, d/h)
        y = y.transpose(1, 2).reshape(b, n, d)  # (B, N, d)
        return self.resid_dropout(self.proj(y))


class MLP(nn.Module):
    """Two-layer GELU MLP."""

    def __init__(self, d_model: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.fc = nn.Linear(d_model, hidden)
        self.proj = nn.Linear(hidden, d_model)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, d) -> (B, N, d)."""
        return self.dropout(self.proj(F.gelu(self.fc(x), approximate="tanh")))


class DiTBlock(nn.Module):
    """adaLN-Zero self-attention, cross-attention to the observation tokens, adaLN-Zero MLP."""

    def __init__(self, d_model: int, n_heads: int, mlp_ratio: float, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(d_model, elementwise_affine=False, eps=1e-6)
        self.self_attn = Attention(d_model, n_heads, dropout)
        self.norm2 = nn.LayerNorm(d_model, eps=1e-6)
        self.cross_attn = Attention(d_model, n_heads, dropout)
        self.norm3 = nn.LayerNorm(d_model, elementwise_affine=False, eps=1e-6)
        self.mlp = MLP(d_model, int(mlp_ratio * d_model), dropout)
        self.adaln = nn.Sequential(nn.SiLU(), nn.Linear(d_model, 6 * d_model))

    def forward(self, x: torch.Tensor, c: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """(B, H, d) action tokens, (B, d) conditioning vector, (B, M, d) observation tokens -> (B, H, d)."""
        shift1, scale1, gate1, shift3, scale3, gate3 = self.adaln(c).chunk(6, dim=-1)  # 6 x (B, d)
        h = modulate(self.norm1(x), shift1, scale1)  # (B, H, d)
        x = x + gate1[:, None] * self.self_attn(h, h)
        x = x + self.cross_attn(self.norm2(x), obs)
        h = modulate(self.norm3(x), shift3, scale3)
        return x + gate3[:, None] * self.mlp(h)


class DiTDenoiser(nn.Module):
    """eps_theta(noisy action chunk, diffusion step, observation tokens) -> predicted noise (or actions).

    Args:
        action_dim: A, size of one action.
        horizon: H, actions per chunk.
        n_obs_tokens: M, observation tokens per sample.
        d_model: width.
        n_layers: blocks.
        n_heads: attention heads.
        mlp_ratio: MLP hidden width / d_model.
        dropout: dropout probability.
    """

    def __init__(
        self,
        action_dim: int,
        horizon: int,
        n_obs_tokens: int,
        d_model: int = 256,
        n_layers: int = 4,
        n_heads: int = 4,
        mlp_ratio: float = 4.0,
        dropout: float = 0.1,
    ) -> None:
        super().__init__()
        self.action_in = nn.Linear(action_dim, d_model)
        self.action_pos = nn.Parameter(torch.zeros(1, horizon, d_model))
        self.obs_pos = nn.Parameter(torch.zeros(1, n_obs_tokens, d_model))  # which frame, which camera
        self.obs_norm = nn.LayerNorm(d_model)
        self.step_embed = nn.Sequential(
            SinusoidalEmbedding(d_model),
            nn.Linear(d_model, 4 * d_model),
            nn.SiLU(),
            nn.Linear(4 * d_model, d_model),
        )
        self.blocks = nn.ModuleList(DiTBlock(d_model, n_heads, mlp_ratio, dropout) for _ in range(n_layers))
        self.final_norm = nn.LayerNorm(d_model, elementwise_affine=False, eps=1e-6)
        self.final_adaln = nn.Sequential(nn.SiLU(), nn.Linear(d_model, 2 * d_model))
        self.action_out = nn.Linear(d_model, action_dim)
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, std=0.02)
                nn.init.zeros_(m.bias)
        nn.init.normal_(self.action_pos, std=0.02)
        nn.init.normal_(self.obs_pos, std=0.02)
        # adaLN-Zero: every modulation and the output layer start at zero.
        for block in self.blocks:
            nn.init.zeros_(block.adaln[-1].weight)
            nn.init.zeros_(block.adaln[-1].bias)
        for layer in (self.final_adaln[-1], self.action_out):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, actions: torch.Tensor, k: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """(B, H, A) noisy actions, (B,) diffusion steps, (B, M, d) observation tokens -> (B, H, A)."""
        x = self.action_in(actions) + self.action_pos  # (B, H, d)
        obs = self.obs_norm(obs + self.obs_pos)  # (B, M, d)
        c = self.step_embed(k) + obs.mean(dim=1)  # (B, d)
        for block in self.blocks:
            x = block(x, c, obs)  # (B, H, d)
        shift, scale = self.final_adaln(c).chunk(2, dim=-1)  # 2 x (B, d)
        return self.action_out(modulate(self.final_norm(x), shift, scale))  # (B, H, A)
