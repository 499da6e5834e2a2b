"""ViT backbones for the lifted encoder, built through timm, and weight loading.

A backbone is a timm ``VisionTransformer``; the Lift3D encoder uses its ``cls_token``,
``pos_embed`` grid, ``norm_pre``, ``blocks`` and ``norm`` and never its ``patch_embed``
(which :func:`build_backbone` removes after loading weights, so that parameter counts and
"full" fine-tuning only cover parts that run).

Weights never come from the network at build time: ``pretrained=True`` looks in the local
Hugging Face hub cache (fill it once, online, with ``timm.create_model(name,
pretrained=True)``), and ``checkpoint=path`` loads a local state dict.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class BackboneSpec:
    """How to build one backbone: a timm architecture, its pretrained tag, overrides."""

    timm_name: str
    pretrained_tag: str | None = None  # timm pretrained tag (``arch.tag``); None = no weights
    kwargs: dict[str, Any] = field(default_factory=dict)
    description: str = ""


BACKBONES: dict[str, BackboneSpec] = {
    "tiny": BackboneSpec(
        "vit_base_patch32_clip_224",
        None,
        dict(embed_dim=128, depth=2, num_heads=4, mlp_ratio=2.0),
        "random-init CLIP-style ViT, width 128, 2 blocks, 7x7 grid (CPU tests, quickstart)",
    ),
    "small": BackboneSpec(
        "vit_base_patch32_clip_224",
        None,
        dict(embed_dim=384, depth=6, num_heads=6),
        "random-init CLIP-style ViT, width 384, 6 blocks, 7x7 grid",
    ),
    "clip_vit_b32": BackboneSpec(
        "vit_base_patch32_clip_quickgelu_224",
        "openai",
        {},
        "OpenAI CLIP ViT-B/32 (the paper's main backbone), 7x7 grid",
    ),
    "dinov2_vit_b14": BackboneSpec(
        "vit_base_patch14_dinov2", "lvd142m", {}, "DINOv2 ViT-B/14, 37x37 grid"
    ),
    "dinov2_vit_l14": BackboneSpec(
        "vit_large_patch14_dinov2", "lvd142m", {}, "DINOv2 ViT-L/14, 37x37 grid"
    ),
    "dinov2_vit_g14": BackboneSpec(
        "vit_giant_patch14_dinov2", "lvd142m", {}, "DINOv2 ViT-g/14, 37x37 grid"
    ),
}

_HUB_FILENAMES = ("model.safetensors", "open_clip_pytorch_model.bin", "pytorch_model.bin")


def _spec(name: str) -> BackboneSpec:
    if name not in BACKBONES:
        raise ValueError(
            f"unknown backbone {name!r}; expected one of {sorted(BACKBONES)} "
            "(set policy.encoder.backbone=...)"
        )
    return BACKBONES[name]


def _cached_hub_file(spec: BackboneSpec) -> str | None:
    """Path of the backbone's weights in the local HF hub cache, or None (no network)."""
    import timm
    from huggingface_hub import try_to_load_from_cache

    cfg = timm.models.get_pretrained_cfg(f"{spec.timm_name}.{spec.pretrained_tag}")
    repo = cfg.hf_hub_id if cfg is not None else None
    if not repo:
        return None
    for filename in _HUB_FILENAMES:
        found = try_to_load_from_cache(repo, filename)
        if isinstance(found, str):
            return found
    return None


def load_checkpoint(
    model: nn.Module, path: str | Path, *, ignore_missing: tuple[str, ...] = ("patch_embed.",)
) -> tuple[list[str], list[str]]:
    """Load a local state dict into ``model`` (``torch.load(weights_only=True)``).

    Accepts a bare state dict or one wrapped under ``"state_dict"``/``"model"``. Keys that
    do not exist in the model are reported, not fatal; shape mismatches raise.

    Args:
        model: the timm ViT to load into.
        path: a ``.pth``/``.pt``/``.bin`` file with tensors only.
        ignore_missing: prefixes of model keys that may be absent without a report (the
            patch embedding, which the lifted encoder never runs and does not save).

    Returns:
        ``(missing_keys, unexpected_keys)``.

    Raises:
        FileNotFoundError: the file does not exist.
        CheckpointCorruptedError: unreadable, failing a lift3d_rl checkpoint's digest, or
            non-finite tensors.
        ValueError: no key of the checkpoint matches the model.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"backbone checkpoint {str(path)!r} not found (policy.encoder.checkpoint=...)"
        )
    from lift3d_rl.training.checkpoint import load_weights_file  # verifies our checkpoints

    state = load_weights_file(path)
    for wrapper in ("state_dict", "model"):
        if isinstance(state, dict) and isinstance(state.get(wrapper), dict):
            state = state[wrapper]
    own = model.state_dict()
    if not any(k in own for k in state):
        raise ValueError(
            f"checkpoint {str(path)!r} shares no key with the backbone "
            f"(e.g. expected {next(iter(own))!r}, got {next(iter(state), None)!r})"
        )
    result = model.load_state_dict(state, strict=False)
    missing = [k for k in result.missing_keys if not k.startswith(ignore_missing)]
    unexpected = list(result.unexpected_keys)
    if missing or unexpected:
        logger.warning(
            "checkpoint %s: %d missing keys %s, %d unexpected keys %s",
            path, len(missing), missing[:8], len(unexpected), unexpected[:8],
        )
    return missing, unexpected


def _create_pretrained(name: str, spec: BackboneSpec) -> nn.Module:
    """The timm model with weights from the local hub cache (checked before building)."""
    import timm

    if spec.pretrained_tag is None:
        raise ValueError(
            f"backbone {name!r} has no pretrained weights; set policy.encoder.pretrained=false "
            f"or pick one of {[n for n, s in BACKBONES.items() if s.pretrained_tag]}"
        )
    path = _cached_hub_file(spec)
    if path is None:
        raise RuntimeError(
            f"pretrained weights for backbone {name!r} "
            f"({spec.timm_name}.{spec.pretrained_tag}) are not in the local Hugging Face "
            "cache and are never downloaded at build time. Either set "
            "policy.encoder.pretrained=false (random init), or point "
            "policy.encoder.checkpoint=/path/to/weights.pth at a local state dict, or fill "
            f"the cache once online: timm.create_model('{spec.timm_name}."
            f"{spec.pretrained_tag}', pretrained=True)"
        )
    return timm.create_model(
        f"{spec.timm_name}.{spec.pretrained_tag}",
        pretrained=True,
        num_classes=0,
        pretrained_cfg_overlay=dict(file=path),
        **spec.kwargs,
    )


def build_backbone(
    name: str, *, pretrained: bool = False, checkpoint: str | Path | None = None
) -> nn.Module:
    """Build the timm ViT named ``name`` (a key of :data:`BACKBONES`), without its head.

    Args:
        name: backbone name.
        pretrained: load the pretrained weights from the local hub cache.
        checkpoint: local state-dict file; takes precedence over ``pretrained``.

    Returns:
        The ``VisionTransformer`` with ``patch_embed`` replaced by ``nn.Identity`` (it is
        never used on point tokens). Attributes ``grid_size`` ``(G_h, G_w)`` and
        ``backbone_name`` are added.

    Raises:
        ValueError: unknown name, or ``pretrained=True`` for a backbone without weights.
        RuntimeError: the pretrained weights are not in the local cache.
    """
    import timm

    spec = _spec(name)
    if checkpoint is None and pretrained:
        model = _create_pretrained(name, spec)
    else:
        model = timm.create_model(spec.timm_name, pretrained=False, num_classes=0, **spec.kwargs)
        if checkpoint is not None:
            load_checkpoint(model, checkpoint)
    grid = tuple(model.patch_embed.grid_size)
    model.patch_embed = nn.Identity()
    model.grid_size = grid
    model.backbone_name = name
    if getattr(model, "no_embed_class", False) or model.num_prefix_tokens != 1:
        raise ValueError(
            f"backbone {name!r} must have exactly one class token with its own position row"
        )
    return model


def positional_grid(backbone: nn.Module) -> torch.Tensor:
    """The backbone's 2D positional-embedding grid (class-token row dropped).

    Returns:
        ``(C, G_h, G_w)`` view of ``backbone.pos_embed`` (gradients flow to it).
    """
    gh, gw = backbone.grid_size
    pos = backbone.pos_embed[0, backbone.num_prefix_tokens :]  # (G_h * G_w, C), row-major
    return pos.reshape(gh, gw, -1).permute(2, 0, 1)


def class_position(backbone: nn.Module) -> torch.Tensor:
    """The class token's own positional embedding, ``(1, 1, C)``."""
    return backbone.pos_embed[:, :1]
