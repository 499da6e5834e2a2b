"""Build the task-aware MAE from its config, and export its encoder for stage 2."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from lift3d_rl.config import MAEModelConfig
from lift3d_rl.models.backbones import build_backbone
from lift3d_rl.models.lora import inject_lora
from lift3d_rl.models.mae.model import MAEEncoder, TaskAwareMAE
from lift3d_rl.weights import FORMAT_VERSION, read_state_dict, write_checkpoint

__all__ = ["ENCODER_FORMAT", "build_mae", "export_encoder"]

ENCODER_FORMAT = "lift3d_rl.mae_encoder"


def build_mae(cfg: MAEModelConfig, image_size: int) -> TaskAwareMAE:
    """The backbone (stage-2 names and weights) with fresh LoRA adapters, plus a decoder.

    Only the adapters and the decoder train (``requires_grad``); every other backbone
    weight, the patch embedding and the positions included, is frozen (the paper's rule).

    Args:
        cfg: the ``mae`` config section.
        image_size: the frames' square side.
    """
    vit = build_backbone(cfg.backbone, pretrained=cfg.pretrained, checkpoint=cfg.checkpoint,
                         keep_patch_embed=True)
    for param in vit.parameters():
        param.requires_grad_(False)
    if cfg.lora.train_extra:
        raise ValueError(
            f"mae.lora.train_extra={list(cfg.lora.train_extra)!r}: must be empty in stage 1 (the "
            "distillation teacher is the backbone with its adapters off, so any other trained "
            "tensor would move the teacher too); set mae.lora.train_extra=[]"
        )
    inject_lora(vit, cfg.lora)
    for name, param in vit.named_parameters():
        param.requires_grad_("lora_" in name)
    model = TaskAwareMAE(
        MAEEncoder(vit, image_size), target=cfg.target, distill=cfg.distill,
        distill_weight=cfg.distill_weight, recon_weight=cfg.recon_weight,
        distill_cls=cfg.distill_cls, depth_norm=cfg.depth_norm, max_depth=cfg.max_depth,
        decoder_dim=cfg.decoder_dim, decoder_depth=cfg.decoder_depth,
        decoder_heads=cfg.decoder_heads,
    )
    return model


def export_encoder(model: TaskAwareMAE, path: str | os.PathLike,
                   meta: dict[str, Any] | None = None) -> Path:
    """Write the encoder with its adapters merged, as a timm state dict (atomic).

    The file is a lift3d_rl weights file, ``{"format_version", "model": <timm ViT keys>,
    "meta": {...}}`` with its sha256 digest (tensors and plain data only), which
    ``policy.encoder.checkpoint=<file>`` verifies and loads into the same backbone for
    stage 2; stage 2 then applies its own update strategy (a fresh LoRA by default).
    """
    vit = model.merged_backbone()
    state = {k: v.detach().cpu().contiguous() for k, v in vit.state_dict().items()}
    info = {"format": ENCODER_FORMAT, "backbone": getattr(vit, "backbone_name", None),
            **(meta or {})}
    return write_checkpoint({"format_version": FORMAT_VERSION, "model": state, "meta": info},
                            path)


def load_encoder_state(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """The timm state dict of an exported encoder file (digest verified)."""
    return read_state_dict(path)
