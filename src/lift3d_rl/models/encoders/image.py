"""2D image baseline encoders over the rendered RGB camera image (``pixels``).

Three registry entries, all reading :data:`lift3d_rl.keys.PIXELS` ``(*B, H, W, 3)`` uint8
(rendered with ``env.render_rgb=true``; ``env.fast_rgb`` picks the cheap lighting):

* ``image_vit`` -- a timm ViT on the image: ``policy.encoder.backbone`` is a name of the
  lifted-ViT table :data:`lift3d_rl.models.backbones.BACKBONES` (``clip_vit_b32``,
  ``dinov2_vit_b14``, ``tiny``, ...) or ``clip_vit_b16``.
* ``r3m`` -- R3M's ResNet (timm ``resnet18/34/50`` architecture, ``tiny`` for tests).
  ``pretrained=true`` downloads the public copy TorchRL hosts
  (``https://pytorch.s3.amazonaws.com/models/rl/r3m/r3m_{18,34,50}.pt``, the file of
  ``torchrl.envs.transforms.R3MTransform``) into torch.hub's cache; ``checkpoint=`` takes
  the official ``model.pt`` (keys under ``"r3m"``, prefixed ``module.convnet.``; the
  language and reward heads are skipped).
* ``vc1`` -- VC-1's MAE ViT (timm ``vit_base_patch16_224`` / ``vit_large_patch16_224``,
  ``tiny`` for tests). ``pretrained=true`` downloads ``pytorch_model.bin`` from the hub
  repos ``facebook/vc1-base`` / ``facebook/vc1-large``; ``checkpoint=`` takes Meta's
  ``vc1_vitb.pth`` (keys under ``"model"``; MAE decoder keys are ignored).

Weights: ``pretrained=true`` downloads through :mod:`lift3d_rl.models.hub` (cache first,
``HF_HOME``/``HF_ENDPOINT``/``HF_HUB_OFFLINE`` respected, one clear error naming
``policy.encoder.checkpoint=`` and ``policy.encoder.pretrained=false``); ``checkpoint=PATH``
loads a local file instead. The image is scaled to [0, 1] and normalised with the weights'
mean/std inside :meth:`forward`.

``policy.encoder.update``: ``frozen`` (backbone fixed and kept in eval mode), ``full``, or
``lora`` (ViTs only; LoRA on the attention ``qkv`` projections, :mod:`lift3d_rl.models.lora`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import torch
from torch import nn

from lift3d_rl.keys import PIXELS
from lift3d_rl.models.backbones import BACKBONES, TIMM, BackboneSpec, create_pretrained
from lift3d_rl.models.hub import hub_file, url_file
from lift3d_rl.models.lora import apply_update_strategy
from lift3d_rl.weights import read_state_dict

if TYPE_CHECKING:
    from tensordict.utils import NestedKey
    from timm.models.resnet import ResNet
    from timm.models.vision_transformer import VisionTransformer

    from lift3d_rl.config import EncoderConfig, EnvConfig

logger = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
POOLING = {"cls": "token", "mean": "avg", "max": "max"}  # EncoderConfig.pooling -> timm


@dataclass(frozen=True)
class ArchSpec:
    """A timm architecture (``timm_name`` + kwargs), its weight prefixes and public copy.

    Attributes:
        hub: ``(repo_id, filename)`` on the Hugging Face hub, or None.
        url: a plain download URL (torch.hub cache), or None.
    """

    timm_name: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    strip_prefixes: tuple[str, ...] = ()
    ignore_prefixes: tuple[str, ...] = ()
    hub: tuple[str, str] | None = None
    url: str | None = None


_TINY_RESNET = "tiny_resnet"  # ResNet with BasicBlocks [1, 1, 1, 1] (4.9M params, tests)

_R3M_URL = "https://pytorch.s3.amazonaws.com/models/rl/r3m/r3m_{}.pt"  # TorchRL's copy
R3M_ARCHS: dict[str, ArchSpec] = {
    name: ArchSpec(
        timm,
        strip_prefixes=("module.convnet.", "convnet.", "module."),
        url=_R3M_URL.format(depth) if depth else None,
    )
    for name, timm, depth in [
        ("resnet50", "resnet50", 50),
        ("resnet34", "resnet34", 34),
        ("resnet18", "resnet18", 18),
        ("tiny", _TINY_RESNET, None),
    ]
}
_VC1_IGNORE = ("decoder", "mask_token", "head.", "fc_norm.")
VC1_ARCHS: dict[str, ArchSpec] = {
    "vit_b16": ArchSpec(
        "vit_base_patch16_224",
        {},
        ("module.", "backbone."),
        _VC1_IGNORE,
        hub=("facebook/vc1-base", "pytorch_model.bin"),
    ),
    "vit_l16": ArchSpec(
        "vit_large_patch16_224",
        {},
        ("module.", "backbone."),
        _VC1_IGNORE,
        hub=("facebook/vc1-large", "pytorch_model.bin"),
    ),
    "tiny": ArchSpec(
        "vit_base_patch16_224",
        dict(embed_dim=64, depth=2, num_heads=2, mlp_ratio=2.0),
        ("module.", "backbone."),
        _VC1_IGNORE,
    ),
}


def _vit_backbones() -> dict[str, Any]:
    """The lifted-ViT backbone table plus CLIP ViT-B/16 (image baselines only)."""
    extra = {
        "clip_vit_b16": BackboneSpec(
            "vit_base_patch16_clip_quickgelu_224", "openai", {}, "OpenAI CLIP ViT-B/16"
        )
    }
    return {**{k: v for k, v in BACKBONES.items() if v.source == TIMM}, **extra}


class ImageEncoder(nn.Module):
    """Normalise an RGB image and embed it with a 2D backbone.

    Args:
        backbone: a timm model with ``num_classes=0`` (returns pooled ``(B, D)`` features)
            and ``num_features``.
        image_size: the expected square image side ``H = W`` (``env.image_size``).
        mean: per-channel mean of the backbone's input normalisation (in [0, 1] units).
        std: per-channel std.
        update: ``"frozen"`` | ``"full"`` | ``"lora"`` (LoRA must already be injected).

    Attributes:
        in_keys: ``[PIXELS]``.
        embed_dim: ``backbone.num_features``.
    """

    mean: torch.Tensor  # buffers, (3, 1, 1)
    std: torch.Tensor

    def __init__(
        self,
        backbone: VisionTransformer | ResNet,
        image_size: int,
        mean: Sequence[float],
        std: Sequence[float],
        update: str,
    ) -> None:
        super().__init__()
        self.in_keys: list[NestedKey] = [PIXELS]
        self.backbone = backbone
        self.image_size = image_size
        self.update = update
        self.embed_dim = int(backbone.num_features)
        self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32).view(3, 1, 1))
        self.register_buffer("std", torch.tensor(std, dtype=torch.float32).view(3, 1, 1))

    def train(self, mode: bool = True) -> ImageEncoder:
        """Like ``nn.Module.train``, but a frozen backbone stays in eval mode (BN stats)."""
        super().train(mode)
        if self.update == "frozen":
            self.backbone.eval()
        return self

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        """Embed images.

        Args:
            pixels: ``(*batch, H, W, 3)`` uint8 RGB in [0, 255] (or float in [0, 1]), with
                ``H = W = image_size``; any number of leading batch dimensions.

        Returns:
            ``(*batch, embed_dim)`` float embeddings.
        """
        s = self.image_size
        if pixels.dim() < 3 or tuple(pixels.shape[-3:]) != (s, s, 3):
            raise ValueError(
                f"{type(self).__name__} expects pixels of shape (*batch, {s}, {s}, 3); got "
                f"{tuple(pixels.shape)} (render with env.render_rgb=true, "
                f"env.image_size={s})"
            )
        batch_shape = pixels.shape[:-3]
        x = pixels.reshape(-1, s, s, 3).permute(0, 3, 1, 2)
        x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
        x = (x - self.mean) / self.std
        return self.backbone(x).reshape(*batch_shape, self.embed_dim)


def _strip_keys(state: Mapping[str, torch.Tensor], strip_prefixes: Sequence[str],
                ignore_prefixes: Sequence[str]) -> dict[str, torch.Tensor]:
    """``state`` with the first matching prefix of ``strip_prefixes`` removed from each key,
    and without the keys that then start with one of ``ignore_prefixes``."""
    stripped: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        for prefix in strip_prefixes:
            if key.startswith(prefix):
                key = key[len(prefix) :]
                break
        if not key.startswith(tuple(ignore_prefixes)):
            stripped[key] = value
    return stripped


def load_prefixed_checkpoint(
    model: nn.Module,
    path: str | Path,
    strip_prefixes: Sequence[str] = (),
    ignore_prefixes: Sequence[str] = (),
    convert: Callable[[dict[str, torch.Tensor]], dict[str, torch.Tensor]] | None = None,
) -> list[str]:
    """Load a local checkpoint whose keys carry a wrapper prefix (R3M, VC-1, DDP saves).

    The file is read by :func:`lift3d_rl.models.backbones.read_state_dict` (``weights_only``;
    a dict wrapped under ``"state_dict"``, ``"model"`` or ``"r3m"`` is unwrapped); the first
    matching prefix of ``strip_prefixes`` is removed from each key; keys starting with
    ``ignore_prefixes`` (after stripping) and keys the model lacks are skipped.

    Args:
        model: the module to load into.
        path: the checkpoint file.
        strip_prefixes: prefixes to strip (e.g. ``"module.convnet."``).
        ignore_prefixes: keys to drop silently (e.g. MAE ``"decoder"`` weights).
        convert: optional state-dict converter applied after stripping (e.g. timm's
            ``checkpoint_filter_fn``).

    Returns:
        The checkpoint keys (after stripping) that were not used.

    Raises:
        FileNotFoundError: no such file.
        RuntimeError: a model parameter is missing from the checkpoint, or shapes differ.
    """
    path = Path(path)
    stripped = _strip_keys(read_state_dict(path), strip_prefixes, ignore_prefixes)
    if convert is not None:
        stripped = convert(stripped)
    own = model.state_dict()
    missing = [k for k in own if k not in stripped]
    if missing:
        raise RuntimeError(
            f"checkpoint {str(path)!r} lacks {len(missing)} of the model's {len(own)} tensors "
            f"(first: {missing[:5]}); checkpoint keys look like {list(stripped)[:5]}"
        )
    bad = [k for k in own if stripped[k].shape != own[k].shape]
    if bad:
        raise RuntimeError(
            f"checkpoint {str(path)!r} has shape mismatches: "
            + ", ".join(
                f"{k}: {tuple(stripped[k].shape)} vs {tuple(own[k].shape)}" for k in bad[:5]
            )
            + " (is env.image_size the checkpoint's resolution?)"
        )
    model.load_state_dict({k: stripped[k] for k in own}, strict=True)
    unused = [k for k in stripped if k not in own]
    logger.info("loaded %s (%d tensors, %d unused)", path, len(own), len(unused))
    return unused


def _apply_update(encoder: ImageEncoder, cfg: EncoderConfig, allow_lora: bool) -> ImageEncoder:
    """Set trainable flags for ``cfg.update`` with :mod:`lift3d_rl.models.lora`."""
    if cfg.update == "lora" and not allow_lora:
        raise ValueError(
            f"policy.encoder.update=lora is supported for ViT backbones only; "
            f"{cfg.name} is a ResNet: set policy.encoder.update=frozen or full"
        )
    if cfg.update == "lora" and "cls_pos" in cfg.lora.train_extra:
        raise ValueError(
            "policy.encoder.lora.train_extra has 'cls_pos': an image ViT's class position is "
            "row 0 of its pos_embed and cannot train apart from it; drop 'cls_pos' (or set "
            "policy.encoder.update=full)"
        )
    apply_update_strategy(encoder.backbone, cfg.update, cfg.lora)
    if cfg.update == "frozen":
        encoder.backbone.eval()
    return encoder


def _check_size(cfg: EncoderConfig, env_cfg: EnvConfig, patch: int) -> int:
    size = env_cfg.image_size
    if size % patch:
        raise ValueError(
            f"{cfg.name} backbone {cfg.backbone!r} has patch size {patch}; env.image_size="
            f"{size} is not a multiple of it (use env.image_size=224)"
        )
    return size


def build_vit(cfg: EncoderConfig, env_cfg: EnvConfig) -> ImageEncoder:
    """Registry entry ``image_vit``: a timm ViT (CLIP, DINOv2, tiny) on the RGB image."""
    import timm

    table = _vit_backbones()
    if cfg.backbone not in table:
        raise ValueError(
            f"unknown image_vit backbone {cfg.backbone!r}; expected one of {sorted(table)} "
            "(set policy.encoder.backbone=...)"
        )
    if cfg.pooling not in POOLING:
        raise ValueError(
            f"unknown pooling {cfg.pooling!r}; expected one of {list(POOLING)} "
            "(set policy.encoder.pooling=...)"
        )
    spec = table[cfg.backbone]
    kwargs = dict(spec.kwargs, num_classes=0, global_pool=POOLING[cfg.pooling])
    kwargs["img_size"] = env_cfg.image_size
    if cfg.checkpoint is None and cfg.pretrained:
        model = _pretrained_vit(spec, cfg, kwargs)
    else:
        model = timm.create_model(spec.timm_name, pretrained=False, **kwargs)
    _check_size(cfg, env_cfg, model.patch_embed.patch_size[0])
    if cfg.checkpoint is not None:
        from timm.models.vision_transformer import checkpoint_filter_fn

        load_prefixed_checkpoint(
            model,
            cfg.checkpoint,
            ("module.",),
            ("head.",),
            lambda s: checkpoint_filter_fn(s, model),
        )
    mean = model.pretrained_cfg.get("mean", IMAGENET_MEAN)
    std = model.pretrained_cfg.get("std", IMAGENET_STD)
    encoder = ImageEncoder(model, env_cfg.image_size, mean, std, cfg.update)
    return _apply_update(encoder, cfg, allow_lora=True)


def _pretrained_vit(spec: Any, cfg: EncoderConfig, kwargs: dict[str, Any]
                    ) -> VisionTransformer:
    """The ViT with timm's pretrained weights (hub cache first, else downloaded)."""
    if not spec.has_weights:
        raise ValueError(
            f"image_vit backbone {cfg.backbone!r} has no pretrained weights; set "
            "policy.encoder.pretrained=false or pick clip_vit_b32, clip_vit_b16, dinov2_vit_b14"
        )
    return create_pretrained(spec.timm_id, f"image_vit backbone {cfg.backbone!r}", **kwargs)


def _weights_file(cfg: EncoderConfig, archs: dict[str, ArchSpec]) -> str:
    """The public copy of an R3M / VC-1 backbone's weights (hub or URL, cache first)."""
    spec = archs[cfg.backbone]
    what = f"{cfg.name} backbone {cfg.backbone!r}"
    if spec.hub is not None:
        return hub_file(spec.hub[0], [spec.hub[1]], what=what)
    if spec.url is not None:
        return url_file(spec.url, what=what)
    raise ValueError(
        f"{cfg.name} backbone {cfg.backbone!r} has no pretrained weights; set "
        f"policy.encoder.pretrained=false or pick one of "
        f"{sorted(n for n, a in archs.items() if a.hub or a.url)}"
    )


_Model = TypeVar("_Model", bound=nn.Module)


def _checkpoint_backbone(
    cfg: EncoderConfig, archs: dict[str, ArchSpec], make: Callable[[ArchSpec], _Model]
) -> _Model:
    """Build ``archs[cfg.backbone]``; load ``cfg.checkpoint``, or the public copy if pretrained."""
    if cfg.backbone not in archs:
        raise ValueError(
            f"unknown {cfg.name} backbone {cfg.backbone!r}; expected one of {sorted(archs)} "
            "(set policy.encoder.backbone=...)"
        )
    spec = archs[cfg.backbone]
    path = cfg.checkpoint
    if path is None and cfg.pretrained:
        path = _weights_file(cfg, archs)
    model = make(spec)
    if path is not None:
        load_prefixed_checkpoint(model, path, spec.strip_prefixes, spec.ignore_prefixes)
    return model


def build_r3m(cfg: EncoderConfig, env_cfg: EnvConfig) -> ImageEncoder:
    """Registry entry ``r3m``: R3M's ResNet on the RGB image (ImageNet normalisation)."""
    import timm
    from timm.models.resnet import BasicBlock, ResNet

    def make(spec: ArchSpec) -> ResNet:
        if spec.timm_name == _TINY_RESNET:
            return ResNet(BasicBlock, [1, 1, 1, 1], num_classes=0)
        return timm.create_model(spec.timm_name, pretrained=False, num_classes=0)

    model = _checkpoint_backbone(cfg, R3M_ARCHS, make)
    encoder = ImageEncoder(model, env_cfg.image_size, IMAGENET_MEAN, IMAGENET_STD, cfg.update)
    return _apply_update(encoder, cfg, allow_lora=False)


def build_vc1(cfg: EncoderConfig, env_cfg: EnvConfig) -> ImageEncoder:
    """Registry entry ``vc1``: VC-1's MAE ViT (class token after the final norm)."""
    import timm

    def make(spec: ArchSpec) -> VisionTransformer:
        return timm.create_model(
            spec.timm_name,
            pretrained=False,
            num_classes=0,
            global_pool="token",
            img_size=env_cfg.image_size,
            **spec.kwargs,
        )

    model = _checkpoint_backbone(cfg, VC1_ARCHS, make)
    _check_size(cfg, env_cfg, model.patch_embed.patch_size[0])
    encoder = ImageEncoder(model, env_cfg.image_size, IMAGENET_MEAN, IMAGENET_STD, cfg.update)
    return _apply_update(encoder, cfg, allow_lora=True)
