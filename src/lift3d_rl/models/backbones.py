"""ViT backbones for the lifted encoder, built through timm, and weight loading.

A backbone is a timm ``VisionTransformer``; the Lift3D encoder uses its ``cls_token``,
``pos_embed`` grid, ``norm_pre``, ``blocks`` and ``norm`` and never its ``patch_embed``
(which :func:`build_backbone` removes after loading weights, so that parameter counts and
"full" fine-tuning only cover parts that run).

Weights: ``pretrained=True`` takes timm's pretrained tag from the Hugging Face hub (cache
first, downloaded once otherwise; :mod:`lift3d_rl.models.hub`), or, for
``lift3d_official_clip``, the official Lift3D stage-1 encoder from ``jiayueru/Lift3d``
converted by :mod:`lift3d_rl.models.official`. ``checkpoint=path`` loads a local file
instead (timm layout, or the official layout for ``lift3d_official_clip``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from lift3d_rl.models import official
from lift3d_rl.models.hub import hub_file
from lift3d_rl.weights import read_state_dict

if TYPE_CHECKING:  # timm is imported where a model is built (import time)
    from timm.models.vision_transformer import VisionTransformer

logger = logging.getLogger(__name__)

TIMM = "timm"
LIFT3D_OFFICIAL = "lift3d_official"


@dataclass(frozen=True)
class BackboneSpec:
    """How to build one backbone: a timm architecture, its weights, overrides.

    Attributes:
        timm_name: timm architecture.
        pretrained_tag: timm pretrained tag (``arch.tag``) for ``source="timm"``; None =
            no weights.
        kwargs: ``timm.create_model`` overrides.
        description: one line for docs.
        source: ``"timm"`` (the tag's hub repo) or ``"lift3d_official"`` (jiayueru/Lift3d).
    """

    timm_name: str
    pretrained_tag: str | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    source: str = TIMM

    @property
    def has_weights(self) -> bool:
        """Whether ``pretrained=True`` has anything to load."""
        return self.source != TIMM or self.pretrained_tag is not None

    @property
    def timm_id(self) -> str:
        """``arch.tag`` (timm's name of the pretrained weights)."""
        return f"{self.timm_name}.{self.pretrained_tag}" if self.pretrained_tag else self.timm_name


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
    "lift3d_official_clip": BackboneSpec(
        "vit_base_patch32_clip_quickgelu_224",
        None,
        dict(pre_norm=False),  # the official encoder runs no ln_pre
        "the official Lift3D stage-1 CLIP ViT-B/32 (jiayueru/Lift3d), 7x7 grid, no ln_pre",
        LIFT3D_OFFICIAL,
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

# the safetensors copies timm prefers over its .bin files (timm.models._hub)
_SAFE_ALTERNATIVES = {
    "pytorch_model.bin": "model.safetensors",
    "open_clip_pytorch_model.bin": "open_clip_model.safetensors",
}


def _spec(name: str) -> BackboneSpec:
    if name not in BACKBONES:
        raise ValueError(
            f"unknown backbone {name!r}; expected one of {sorted(BACKBONES)} "
            "(set policy.encoder.backbone=...)"
        )
    return BACKBONES[name]


def load_state(
    model: nn.Module,
    state: dict[str, Any],
    origin: str,
    *,
    ignore_missing: tuple[str, ...] = ("patch_embed.",),
) -> tuple[list[str], list[str]]:
    """Load ``state`` into ``model`` (``strict=False``), reporting key differences.

    Args:
        model: the timm ViT.
        state: a state dict in the model's layout.
        origin: where it came from (for messages).
        ignore_missing: prefixes of model keys that may be absent without a report (the
            patch embedding, which the lifted encoder never runs and does not save).

    Returns:
        ``(missing_keys, unexpected_keys)``.

    Raises:
        ValueError: no key of ``state`` matches the model.
    """
    own = model.state_dict()
    if not any(k in own for k in state):
        raise ValueError(
            f"checkpoint {origin!r} shares no key with the backbone "
            f"(e.g. expected {next(iter(own))!r}, got {next(iter(state), None)!r})"
        )
    result = model.load_state_dict(state, strict=False)
    missing = [k for k in result.missing_keys if not k.startswith(ignore_missing)]
    unexpected = list(result.unexpected_keys)
    if missing or unexpected:
        logger.warning(
            "checkpoint %s: %d missing keys %s, %d unexpected keys %s",
            origin, len(missing), missing[:8], len(unexpected), unexpected[:8],
        )
    return missing, unexpected


def load_backbone_weights(
    model: nn.Module, path: str | Path, *, ignore_missing: tuple[str, ...] = ("patch_embed.",)
) -> tuple[list[str], list[str]]:
    """Load a local weights file into ``model`` (:func:`read_state_dict` + :func:`load_state`).

    (A run's checkpoint is read by :func:`lift3d_rl.runs.checkpoint.load_checkpoint`.)

    Returns:
        ``(missing_keys, unexpected_keys)``.

    Raises:
        FileNotFoundError: the file does not exist.
        CheckpointCorruptedError: unreadable, failing a lift3d_rl checkpoint's digest, or
            non-finite tensors.
        ValueError: no key of the checkpoint matches the model.
    """
    return load_state(model, read_state_dict(path), str(path), ignore_missing=ignore_missing)



def timm_hub_files(timm_id: str) -> tuple[str, list[str]]:
    """The hub repo and candidate files timm itself would load for ``arch.tag``.

    timm tries the safetensors alternative first, then its configured file
    (``pytorch_model.bin`` unless the pretrained config names another).
    """
    import timm

    cfg = timm.models.get_pretrained_cfg(timm_id)
    if cfg is None or not cfg.hf_hub_id:
        raise ValueError(f"timm has no hub copy of {timm_id!r}")
    repo = cfg.hf_hub_id.split("@")[0]
    filename = cfg.hf_hub_filename or "pytorch_model.bin"
    if not filename.endswith(".bin"):
        return repo, [filename]
    return repo, [_SAFE_ALTERNATIVES.get(filename, filename[:-4] + ".safetensors"), filename]


def create_pretrained(timm_id: str, what: str, **kwargs: Any) -> nn.Module:
    """``timm.create_model(timm_id, pretrained=True, **kwargs)`` with the hub file resolved here.

    The file comes from :func:`lift3d_rl.models.hub.hub_file` (cache first, one clear
    error); timm then loads it with its own key conversion (``checkpoint_filter_fn``:
    OpenAI / open_clip layouts, position-embedding resampling, head removal).
    """
    import timm

    repo, filenames = timm_hub_files(timm_id)
    path = hub_file(repo, filenames, what=f"{what} (timm {timm_id})")
    return timm.create_model(
        timm_id, pretrained=True, pretrained_cfg_overlay=dict(file=path), **kwargs
    )


def _local_state(name: str, spec: BackboneSpec, checkpoint: str | Path) -> dict[str, Any]:
    """``checkpoint=`` for the lifted backbone: timm layout, or the official one (converted)."""
    state = read_state_dict(checkpoint)
    if official.is_official_layout(state):
        if spec.source != LIFT3D_OFFICIAL:
            raise ValueError(
                f"{str(checkpoint)!r} is an official Lift3D encoder checkpoint (resblocks.*, "
                f"cls_pos); load it with policy.encoder.backbone=lift3d_official_clip, not {name!r}"
            )
        pos = official.load_clip_positional_embedding(official.official_clip_file(checkpoint))
        state = official.convert_official_checkpoint(state, pos)
    return state


def build_backbone(
    name: str,
    *,
    pretrained: bool = False,
    checkpoint: str | Path | None = None,
    keep_patch_embed: bool = False,
) -> VisionTransformer:
    """Build the timm ViT named ``name`` (a key of :data:`BACKBONES`), without its head.

    Args:
        name: backbone name.
        pretrained: load its pretrained weights (hub cache first, else downloaded).
        checkpoint: local weights file; takes precedence over ``pretrained``.
        keep_patch_embed: keep the image patch embedding (stage-1 MAE on images).

    Returns:
        The ``VisionTransformer`` with ``patch_embed`` replaced by ``nn.Identity`` (it is
        never used on point tokens) unless ``keep_patch_embed``. Attributes
        ``grid_size`` ``(G_h, G_w)`` and ``backbone_name`` are added.

    Raises:
        ValueError: unknown name, ``pretrained=True`` for a backbone without weights, or
            an official checkpoint given to a non-official backbone.
        WeightsUnavailableError: the weights are neither cached nor downloadable.
    """
    import timm

    spec = _spec(name)
    if checkpoint is None and pretrained and not spec.has_weights:
        raise ValueError(
            f"backbone {name!r} has no pretrained weights; set policy.encoder.pretrained=false "
            f"or pick one of {[n for n, s in BACKBONES.items() if s.has_weights]}"
        )
    if checkpoint is None and pretrained and spec.source == TIMM:
        model: VisionTransformer = create_pretrained(spec.timm_id, f"backbone {name!r}",
                                                     num_classes=0, **spec.kwargs)
    else:  # weights first (fail before building), then the random-init model to load into
        state, origin = None, str(checkpoint)
        if checkpoint is not None:
            state = _local_state(name, spec, checkpoint)
        elif pretrained:  # the official stage-1 encoder
            state, origin = official.load_official_stage1(), official.OFFICIAL_REPO
        model = timm.create_model(spec.timm_name, pretrained=False, num_classes=0, **spec.kwargs)
        if state is not None:
            load_state(model, state, origin)
    grid = tuple(model.patch_embed.grid_size)
    if not keep_patch_embed:
        model.patch_embed = nn.Identity()
    model.grid_size = grid
    model.backbone_name = name
    if getattr(model, "no_embed_class", False) or model.num_prefix_tokens != 1:
        raise ValueError(
            f"backbone {name!r} must have exactly one class token with its own position row"
        )
    return model


def positional_grid(backbone: VisionTransformer) -> torch.Tensor:
    """The backbone's 2D positional-embedding grid (class-token row dropped).

    Returns:
        ``(C, G_h, G_w)`` view of ``backbone.pos_embed`` (gradients flow to it).
    """
    gh, gw = backbone.grid_size
    pos = backbone.pos_embed[0, backbone.num_prefix_tokens :]  # (G_h * G_w, C), row-major
    return pos.reshape(gh, gw, -1).permute(2, 0, 1)


def class_position(backbone: VisionTransformer) -> torch.Tensor:
    """The class token's own positional embedding, ``(1, 1, C)``."""
    return backbone.pos_embed[:, :1]
