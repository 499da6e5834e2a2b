"""The task-aware masked autoencoder: adapted ViT on visible patches + a light decoder.

* :class:`MAEEncoder` runs the stage-2 backbone (the same timm ViT and names as
  :mod:`lift3d_rl.models.backbones`, so its weights hand over unchanged) on the visible
  patches only: patch embedding + its positional row, then ``[CLS]`` with its own
  position, ``norm_pre``, the blocks and ``norm`` (the sequence the lifted encoder uses).
  LoRA adapters (peft, on each block's ``qkv``) are the only encoder weights that train.
* :class:`MAEDecoder` (MAE's recipe, He et al. 2022): project the encoded tokens to the
  decoder width, put a shared learned mask token at every masked position, add fixed 2D
  sin-cos positions, a few pre-norm transformer blocks, and a linear head predicting the
  target values of every patch. Sizes are configurable (``mae.decoder_*``): the default
  (width 128, 2 blocks) keeps the CPU recipe fast; the ``paper`` preset uses MAE's 512 x 8
  (the decoder is discarded after pretraining, so its size only costs pretraining time).
* :class:`TaskAwareMAE` computes the paper's loss
  ``L = w_d * |E(x_vis) - E_pre(x_vis)|_1 + w_r * |D(E(x_vis) || x_mask) - target|_1``.
  The frozen teacher ``E_pre`` is the *same* backbone with its adapters switched off
  (its base weights never train), so no second copy is kept and it cannot drift.
  Distilled outputs: the final-norm tokens of the visible patches and, with
  ``distill_cls``, the class token too (stage 2 pools the class token, so it is the output
  most worth preserving); the reconstruction loss covers the masked patches only.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Iterator
from typing import TYPE_CHECKING

import torch
from torch import nn

from lift3d_rl.models.lora import merge_lora
from lift3d_rl.models.mae.targets import (
    depth_target,
    l1_distillation,
    masked_l1,
    rgb_target,
    target_channels,
)

if TYPE_CHECKING:
    from timm.models.vision_transformer import VisionTransformer

__all__ = ["MAEDecoder", "MAEEncoder", "TaskAwareMAE", "adapters_disabled", "sincos_2d"]


def sincos_2d(grid: int, dim: int) -> torch.Tensor:
    """Fixed 2D sin-cos positions ``(grid * grid, dim)`` (half the channels per axis).

    Examples:
        >>> sincos_2d(7, 16).shape
        torch.Size([49, 16])
    """
    if dim % 4:
        raise ValueError(f"decoder width must be a multiple of 4; got {dim}")
    quarter = dim // 4
    omega = 1.0 / 10000 ** (torch.arange(quarter, dtype=torch.float64) / quarter)
    ys, xs = torch.meshgrid(torch.arange(grid, dtype=torch.float64),
                            torch.arange(grid, dtype=torch.float64), indexing="ij")
    parts = []
    for coord in (ys.flatten(), xs.flatten()):
        angle = coord[:, None] * omega[None]
        parts += [angle.sin(), angle.cos()]
    return torch.cat(parts, dim=1).float()


@contextlib.contextmanager
def adapters_disabled(module: nn.Module) -> Iterator[None]:
    """Run ``module`` as its frozen base model: every peft LoRA layer switched off."""
    from peft.tuners.lora import LoraLayer

    layers = [m for m in module.modules() if isinstance(m, LoraLayer)]
    for layer in layers:
        layer.enable_adapters(False)
    try:
        yield
    finally:
        for layer in layers:
            layer.enable_adapters(True)  # re-enables (and un-freezes) the active adapters


class MAEEncoder(nn.Module):
    """The backbone on the visible patches of an RGB image.

    Args:
        vit: a timm ``VisionTransformer`` with its ``patch_embed`` (from
            ``build_backbone(..., keep_patch_embed=True)``).
        image_size: square input side ``S`` (a multiple of the patch size). When the
            image's patch grid differs from the backbone's positional grid (DINOv2's 37 x 37
            at 224 px), the positions are resampled on the fly; the stored ``pos_embed`` is
            left as it is, so the weights still fit stage 2.

    Attributes:
        patch_size: the backbone's patch size (pixels).
        grid: patches per side.
        num_patches: ``grid * grid``.
        embed_dim: the backbone's width.
    """

    mean: torch.Tensor  # buffers, (3,)
    std: torch.Tensor

    def __init__(self, vit: VisionTransformer, image_size: int) -> None:
        super().__init__()
        self.vit = vit
        self.patch_size = int(vit.patch_embed.patch_size[0])
        if image_size % self.patch_size:
            raise ValueError(f"frames.image_size={image_size} is not a multiple of the "
                             f"backbone's patch size {self.patch_size}")
        self.image_size = int(image_size)
        self.grid = image_size // self.patch_size
        self.num_patches = self.grid * self.grid
        self.embed_dim = int(vit.embed_dim)
        cfg = getattr(vit, "pretrained_cfg", {}) or {}
        self.register_buffer("mean", torch.tensor(cfg.get("mean", (0.5, 0.5, 0.5))).float())
        self.register_buffer("std", torch.tensor(cfg.get("std", (0.5, 0.5, 0.5))).float())

    def positions(self) -> torch.Tensor:
        """``(1, 1 + N, D)``: the class row and the patch rows at this image's grid."""
        from timm.layers import resample_abs_pos_embed

        pos = self.vit.pos_embed
        old = tuple(self.vit.patch_embed.grid_size)
        if old == (self.grid, self.grid):
            return pos
        return resample_abs_pos_embed(pos, new_size=(self.grid, self.grid), old_size=old,
                                      num_prefix_tokens=1)

    def patch_tokens(self, pixels: torch.Tensor) -> torch.Tensor:
        """``(B, S, S, 3)`` uint8 -> ``(B, N, D)`` embedded patches with their positions."""
        s = self.image_size
        if pixels.dim() != 4 or tuple(pixels.shape[1:]) != (s, s, 3):
            raise ValueError(f"expected pixels (B, {s}, {s}, 3); got {tuple(pixels.shape)}")
        x = pixels.permute(0, 3, 1, 2).float() / 255.0
        x = (x - self.mean.view(1, 3, 1, 1)) / self.std.view(1, 3, 1, 1)
        pe = self.vit.patch_embed
        x = pe.norm(pe.proj(x).flatten(2).transpose(1, 2))
        return x + self.positions()[:, 1:]

    def forward(self, pixels: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        """Encode the visible patches.

        Args:
            pixels: ``(B, S, S, 3)`` uint8.
            visible: ``(B, V)`` int64 indices of the visible patches.

        Returns:
            ``(B, 1 + V, D)``: the class token then the visible tokens, after ``norm``.
        """
        vit = self.vit
        x = self.patch_tokens(pixels)
        x = x.gather(1, visible.unsqueeze(-1).expand(-1, -1, x.shape[-1]))
        cls = (vit.cls_token + self.positions()[:, :1]).expand(x.shape[0], -1, -1)
        x = vit.norm_pre(torch.cat([cls, x], dim=1))
        return vit.norm(vit.blocks(x))


class MAEDecoder(nn.Module):
    """MAE decoder: encoded visible tokens + mask tokens -> per-patch target values.

    Args:
        embed_dim: encoder width ``D``.
        grid: patch grid side (``N = grid ** 2``).
        out_dim: values predicted per patch (``P * P * channels``).
        dim: decoder width.
        depth: decoder blocks.
        heads: decoder attention heads.
    """

    pos: torch.Tensor  # buffer (not saved), (1, 1 + N, dim)

    def __init__(self, embed_dim: int, grid: int, out_dim: int, *, dim: int = 128,
                 depth: int = 2, heads: int = 4) -> None:
        super().__init__()
        from timm.models.vision_transformer import Block

        if depth < 1 or dim % heads:
            raise ValueError(f"need mae.decoder_depth >= 1 and decoder_dim % decoder_heads == 0;"
                             f" got depth {depth}, dim {dim}, heads {heads}")
        self.num_patches = grid * grid
        self.embed = nn.Linear(embed_dim, dim)
        self.mask_token = nn.Parameter(torch.zeros(1, 1, dim))
        nn.init.trunc_normal_(self.mask_token, std=0.02)
        pos = torch.cat([torch.zeros(1, dim), sincos_2d(grid, dim)], dim=0)
        self.register_buffer("pos", pos.unsqueeze(0), persistent=False)
        self.blocks = nn.Sequential(*[Block(dim, heads, mlp_ratio=4.0, qkv_bias=True)
                                      for _ in range(depth)])
        self.norm = nn.LayerNorm(dim)
        self.head = nn.Linear(dim, out_dim)

    def forward(self, encoded: torch.Tensor, visible: torch.Tensor) -> torch.Tensor:
        """``(B, 1 + V, D)`` and ``(B, V)`` indices -> ``(B, N, out_dim)`` for every patch."""
        x = self.embed(encoded)
        b, _, dim = x.shape
        full = self.mask_token.expand(b, self.num_patches, dim).clone()
        full = full.scatter(1, visible.unsqueeze(-1).expand(-1, -1, dim), x[:, 1:])
        x = torch.cat([x[:, :1], full], dim=1) + self.pos
        return self.head(self.norm(self.blocks(x)))[:, 1:]


class TaskAwareMAE(nn.Module):
    """Encoder (with LoRA) + decoder + the paper's two L1 losses.

    Args:
        encoder: :class:`MAEEncoder` whose ViT has peft LoRA adapters.
        target: ``"depth"`` | ``"rgb"`` | ``"rgb+depth"``.
        distill: add the distillation loss.
        distill_weight: the distillation loss's weight.
        recon_weight: the reconstruction loss's weight.
        distill_cls: also distil the class token.
        depth_norm: see :mod:`lift3d_rl.models.mae.targets`.
        max_depth: see :mod:`lift3d_rl.models.mae.targets`.
        decoder_dim: decoder width.
        decoder_depth: decoder blocks.
        decoder_heads: decoder attention heads.
    """

    def __init__(self, encoder: MAEEncoder, *, target: str = "depth", distill: bool = True,
                 distill_weight: float = 1.0, recon_weight: float = 1.0,
                 distill_cls: bool = True, depth_norm: str = "image", max_depth: float = 3.0,
                 decoder_dim: int = 128, decoder_depth: int = 2, decoder_heads: int = 4) -> None:
        super().__init__()
        self.encoder = encoder
        self.target, self.channels = target, target_channels(target)
        self.distill, self.distill_cls = distill, distill_cls
        self.distill_weight, self.recon_weight = float(distill_weight), float(recon_weight)
        self.depth_norm, self.max_depth = depth_norm, float(max_depth)
        p = encoder.patch_size
        self.decoder = MAEDecoder(encoder.embed_dim, encoder.grid, p * p * self.channels,
                                  dim=decoder_dim, depth=decoder_depth, heads=decoder_heads)

    def targets(self, pixels: torch.Tensor,
                depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, N, P * P * C)`` target values and their validity for this ``target``."""
        p = self.encoder.patch_size
        parts, valid = [], []
        if "rgb" in self.target:
            rgb = rgb_target(pixels, p, self.encoder.mean, self.encoder.std)
            parts.append(rgb)
            valid.append(torch.ones_like(rgb, dtype=torch.bool))
        if "depth" in self.target:
            d, v = depth_target(depth, p, norm=self.depth_norm, max_depth=self.max_depth)
            parts.append(d)
            valid.append(v)
        return torch.cat(parts, -1), torch.cat(valid, -1)

    def forward(self, pixels: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor,
                visible: torch.Tensor) -> dict[str, torch.Tensor]:
        """Losses of one batch.

        Args:
            pixels: ``(B, S, S, 3)`` uint8.
            depth: ``(B, S, S)`` metres.
            mask: ``(B, N)`` bool, ``True`` = masked.
            visible: ``(B, V)`` indices of the visible patches (``~mask``, increasing).

        Returns:
            ``loss``, ``loss_recon``, ``loss_distill`` (scalars) and ``pred``
            ``(B, N, P * P * C)``.
        """
        encoded = self.encoder(pixels, visible)
        pred = self.decoder(encoded, visible)
        target, valid = self.targets(pixels, depth)
        recon = masked_l1(pred, target, valid, mask)
        if self.distill:
            with torch.no_grad(), adapters_disabled(self.encoder.vit):
                teacher = self.encoder(pixels, visible)
            start = 0 if self.distill_cls else 1
            distill = l1_distillation(encoded[:, start:], teacher[:, start:])
        else:
            distill = torch.zeros((), device=recon.device)
        loss = self.recon_weight * recon + self.distill_weight * distill
        return {"loss": loss, "loss_recon": recon, "loss_distill": distill, "pred": pred}

    def merged_backbone(self) -> nn.Module:
        """A copy of the backbone with the adapters merged in (timm layout, no peft)."""
        vit = copy.deepcopy(self.encoder.vit)
        merge_lora(vit)
        return vit
