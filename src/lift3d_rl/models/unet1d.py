"""A 1-D conditional U-Net over action sequences (the denoiser of Diffusion Policy / DP3).

Source layout: DP3's ``ConditionalUnet1D`` with ``condition_type="film"`` (itself Diffusion
Policy's, Chi et al., RSS 2023), written here from its description:

* the diffusion step ``t`` -> sinusoidal embedding (``step_embed_dim``) -> Linear(x4) ->
  Mish -> Linear, concatenated with the global condition (the observation features);
* down path: per level ``d`` of ``down_dims``, two FiLM residual blocks then a stride-2
  Conv1d (none after the last level); two FiLM residual blocks in the middle;
* up path: per level, concatenate the skip connection, two FiLM residual blocks, a
  ConvTranspose1d(4, 2, 1) upsampling;
* out: Conv1d block then a 1x1 Conv1d back to the action size.

A FiLM residual block is ``Conv1d -> GroupNorm -> Mish``, a per-channel scale and bias
predicted from the condition by ``Mish -> Linear``, a second ``Conv1d -> GroupNorm ->
Mish``, plus a 1x1 Conv1d residual when the channel count changes. With DP3's MetaWorld
settings (``down_dims`` 512-1024-2048, step embedding 128, kernel 5, 8 groups, a 256-d
condition) it has 255,074,436 parameters, as the source.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import cast

import torch
from torch import nn


class SinusoidalEmbedding(nn.Module):
    """Transformer-style embedding of a (diffusion) step: ``(B,) -> (B, dim)``, sin then cos."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        if dim < 4 or dim % 2:
            raise ValueError(f"the step embedding size must be even and >= 4; got {dim}")
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        """``(B,)`` steps (any dtype) -> ``(B, dim)`` float32."""
        half = self.dim // 2
        freq = torch.exp(torch.arange(half, device=t.device) * (-math.log(10000.0) / (half - 1)))
        args = t.float()[:, None] * freq[None]
        return torch.cat([args.sin(), args.cos()], dim=-1)


class ConvBlock(nn.Sequential):
    """``Conv1d(kernel, same padding) -> GroupNorm -> Mish`` on ``(B, C, T)``."""

    def __init__(self, in_ch: int, out_ch: int, kernel: int, groups: int) -> None:
        if out_ch % groups:
            raise ValueError(f"{out_ch} channels cannot form {groups} groups; change groups")
        super().__init__(
            nn.Conv1d(in_ch, out_ch, kernel, padding=kernel // 2),
            nn.GroupNorm(groups, out_ch),
            nn.Mish(),
        )


class FiLMResidualBlock(nn.Module):
    """Two conv blocks with a FiLM modulation (scale, bias from the condition) in between.

    Args:
        in_ch: input channels.
        out_ch: output channels.
        cond_dim: condition size.
        kernel: convolution kernel size (odd).
        groups: GroupNorm groups.

    ``(B, in_ch, T), (B, cond_dim) -> (B, out_ch, T)``.
    """

    def __init__(self, in_ch: int, out_ch: int, cond_dim: int, kernel: int, groups: int) -> None:
        super().__init__()
        self.out_ch = out_ch
        self.conv1 = ConvBlock(in_ch, out_ch, kernel, groups)
        self.conv2 = ConvBlock(out_ch, out_ch, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * out_ch))
        self.residual = nn.Conv1d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """``(B, in_ch, T), (B, cond_dim) -> (B, out_ch, T)``."""
        scale, bias = self.film(cond).view(-1, 2, self.out_ch, 1).unbind(dim=1)
        h = self.conv2(scale * self.conv1(x) + bias)
        return h + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """Denoiser ``(noisy action sequence, step, condition) -> (B, H, A)``.

    Args:
        action_dim: action size ``A`` (the sequence's channels).
        cond_dim: size of the global condition (observation features), 0 for none.
        down_dims: channels of each resolution level.
        step_embed_dim: size of the diffusion-step embedding.
        kernel: convolution kernel size (odd).
        groups: GroupNorm groups.

    The horizon ``H`` must be divisible by ``2 ** (len(down_dims) - 1)``.
    """

    def __init__(self, action_dim: int, cond_dim: int, down_dims: Sequence[int] = (512, 1024, 2048),
                 step_embed_dim: int = 128, kernel: int = 5, groups: int = 8) -> None:
        super().__init__()
        if not down_dims:
            raise ValueError("down_dims must list at least one level")
        if kernel % 2 == 0:
            raise ValueError(f"the kernel size must be odd; got {kernel}")
        self.action_dim, self.levels = action_dim, len(down_dims)
        self.step_encoder = nn.Sequential(
            SinusoidalEmbedding(step_embed_dim),
            nn.Linear(step_embed_dim, 4 * step_embed_dim),
            nn.Mish(),
            nn.Linear(4 * step_embed_dim, step_embed_dim),
        )
        c = step_embed_dim + cond_dim
        dims = [action_dim, *down_dims]
        pairs = list(zip(dims[:-1], dims[1:], strict=True))
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(pairs):
            last = i == len(pairs) - 1
            self.down.append(nn.ModuleList([
                FiLMResidualBlock(a, b, c, kernel, groups),
                FiLMResidualBlock(b, b, c, kernel, groups),
                nn.Identity() if last else nn.Conv1d(b, b, 3, stride=2, padding=1),
            ]))
        mid = dims[-1]
        self.mid = nn.ModuleList([FiLMResidualBlock(mid, mid, c, kernel, groups)
                                  for _ in range(2)])
        self.up = nn.ModuleList()
        for a, b in reversed(pairs[1:]):
            self.up.append(nn.ModuleList([
                FiLMResidualBlock(2 * b, a, c, kernel, groups),
                FiLMResidualBlock(a, a, c, kernel, groups),
                nn.ConvTranspose1d(a, a, 4, stride=2, padding=1),
            ]))
        self.out = nn.Sequential(ConvBlock(dims[1], dims[1], kernel, groups),
                                 nn.Conv1d(dims[1], action_dim, 1))

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor | int,
                cond: torch.Tensor | None = None) -> torch.Tensor:
        """Predict from a noisy sequence.

        Args:
            sample: ``(B, H, A)`` noisy (normalised) action sequences.
            timestep: ``(B,)`` or a scalar diffusion step.
            cond: ``(B, cond_dim)`` observation features (``None`` when ``cond_dim == 0``).

        Returns:
            ``(B, H, A)``: the denoised sequence or the noise, per the training target.
        """
        b, h, a = sample.shape
        if a != self.action_dim or h % 2 ** (self.levels - 1):
            raise ValueError(
                f"sample must be (B, H, {self.action_dim}) with H divisible by "
                f"{2 ** (self.levels - 1)}; got {tuple(sample.shape)}"
            )
        t = torch.as_tensor(timestep, device=sample.device).reshape(-1).expand(b)
        c = self.step_encoder(t)
        if cond is not None:
            c = torch.cat([c, cond], dim=-1)
        x = sample.transpose(1, 2)
        skips = []
        for block1, block2, downsample in _levels(self.down):
            x = block2(block1(x, c), c)
            skips.append(x)
            x = downsample(x)
        for block in self.mid:
            x = block(x, c)
        for block1, block2, upsample in _levels(self.up):
            x = upsample(block2(block1(torch.cat([x, skips.pop()], dim=1), c), c))
        return self.out(x).transpose(1, 2)


def _levels(levels: nn.ModuleList) -> Iterable[Iterable[nn.Module]]:
    """``levels`` typed as what it is, a ``ModuleList`` of block lists (to a type checker a
    ``ModuleList`` holds plain modules, which cannot be unpacked)."""
    return cast("Iterable[Iterable[nn.Module]]", levels)
