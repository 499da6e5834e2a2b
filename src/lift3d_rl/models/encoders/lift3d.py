"""The Lift3D encoder: point cloud -> tokens + centres -> lifted ViT -> embedding.

Two stages, each a plain ``nn.Module`` (testable without TensorDict) and each wrapped in
its own ``TensorDictModule`` by :meth:`Lift3DEncoder.td_modules`:

1. :class:`PointTokenize`: normalise world-frame points (``normalize="workspace"``: the
   fixed crop box -> ``[-1, 1]^3``, sample-independent; ``"unit_sphere"``: per-sample
   centroid and max radius, like the official code), then :class:`PointTokenizer`.
   ``point_cloud`` -> ``("policy", "tokens")``, ``("policy", "centers")`` (normalised).
2. :class:`LiftedViT`: token + positional embedding (lifted from the backbone's own 2D
   grid, or newly learned), a class token with its own position (the backbone's, a
   trainable copy of them, or new ones as in the official code: ``class_token``),
   ``norm_pre``, blocks and ``norm``; pooled (class token, mean or max over tokens).
   ``tokens``, ``centers`` -> ``("policy", "embedding")``.

Leading batch dimensions are arbitrary (``(*B, N, 3)`` in, ``(*B, D)`` out), so a single
env step (``batch_size=[]``) and a replay-buffer batch both work.

Per-point colour is not used: the tokenizer groups and embeds xyz positions and the lifting
places tokens by their 3D centres, so ``policy.encoder.use_color`` is ignored here (said
once when the encoder is built); the colour-reading encoders are ``pointnet``,
``pointnet_lite``, ``pointnet2`` and ``dp3_encoder``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from lift3d_rl.config import EncoderConfig, ResolvedEnvConfig
from lift3d_rl.console import say
from lift3d_rl.geometry import NORMALIZATIONS, normalize_points
from lift3d_rl.keys import CENTERS, EMBEDDING, POINT_CLOUD, TOKEN_INDEX, TOKENS
from lift3d_rl.models.backbones import build_backbone, class_position, positional_grid
from lift3d_rl.models.lifting import (
    LIFTINGS,
    PLANE_SETS,
    LearnedPositionalEmbedding,
    MultiPlaneLifting,
    plane_names,
)
from lift3d_rl.models.lora import apply_update_strategy, lora_config_problems
from lift3d_rl.models.tokenizer import PointTokenizer

if TYPE_CHECKING:
    from timm.models.vision_transformer import VisionTransformer

POOLINGS = ("cls", "mean", "max")
POSITIONAL_EMBEDDINGS = ("lifted", "learned")
CLASS_TOKENS = ("backbone", "copy", "new")
LIFTING_CHOICES = ("auto", *LIFTINGS)
# Backbones pretrained with the official projection: "auto" lifts their PEs the same way.
OFFICIAL_LIFTING_BACKBONES = ("lift3d_official_clip",)


def resolve_lifting(cfg: EncoderConfig) -> str:
    """``cfg.lifting`` with ``"auto"`` resolved (``"official"`` for the official encoder)."""
    _check(cfg.lifting, LIFTING_CHOICES, "lifting")
    if cfg.lifting != "auto":
        return cfg.lifting
    return "official" if cfg.backbone in OFFICIAL_LIFTING_BACKBONES else "position"


def lift3d_problems(cfg: EncoderConfig, prefix: str = "policy.encoder") -> list[str]:
    """The settings of a Lift3D encoder that do not fit together, each naming its option.

    Checked by :mod:`lift3d_rl.models.checks` before any work and by :func:`build` before the
    (possibly downloading) backbone build. Single values (unknown names) are checked
    elsewhere; a pair with an unknown value is left to those checks.
    """
    out = []
    if (cfg.update == "lora" and "cls_pos" in cfg.lora.train_extra
            and cfg.class_token == "backbone"):
        out.append(f"{prefix}.lora.train_extra has 'cls_pos' but {prefix}.class_token="
                   "'backbone' (its position is row 0 of the backbone's PE grid, the grid the "
                   "lifting reads): set class_token=copy or new")
    if (cfg.positional_embedding == "lifted" and cfg.lifting in LIFTING_CHOICES
            and cfg.num_planes in PLANE_SETS):
        try:  # official: 6 views only
            plane_names(resolve_lifting(cfg), cfg.num_planes)
        except ValueError as err:
            out.append(str(err))
    return out


def _check(value: object, choices: tuple[object, ...], option: str) -> None:
    if value not in choices:
        raise ValueError(
            f"unknown {option} {value!r}; expected one of {list(choices)} "
            f"(set policy.encoder.{option}=...)"
        )


class PointTokenize(nn.Module):
    """Normalise world-frame points, then tokenize.

    Args:
        tokenizer: the point tokenizer.
        normalize: ``"workspace"`` or ``"unit_sphere"``.
        crop_low: the workspace box's low corner (metres, world frame) for ``"workspace"``.
        crop_high: its high corner.
    """

    crop_low: torch.Tensor  # buffers, (3,)
    crop_high: torch.Tensor

    def __init__(
        self,
        tokenizer: PointTokenizer,
        *,
        normalize: str = "workspace",
        crop_low: list[float] | tuple[float, ...] = (-1.0, -1.0, -1.0),
        crop_high: list[float] | tuple[float, ...] = (1.0, 1.0, 1.0),
    ) -> None:
        super().__init__()
        _check(normalize, NORMALIZATIONS, "normalize")
        self.tokenizer = tokenizer
        self.normalize = normalize
        self.register_buffer("crop_low", torch.tensor(list(crop_low), dtype=torch.float32))
        self.register_buffer("crop_high", torch.tensor(list(crop_high), dtype=torch.float32))

    def normalise(self, points: torch.Tensor) -> torch.Tensor:
        """``(B, N, 3)`` world-frame metres -> the encoder's ``[-1, 1]^3`` frame."""
        return normalize_points(points, self.normalize, self.crop_low, self.crop_high)

    def forward(self, points: torch.Tensor, index: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(*B, N, 3)`` -> tokens ``(*B, T, D)``, centres ``(*B, T, 3)`` (normalised).

        ``index``: the clouds' cached token index ``(*B, L)`` (:meth:`token_index`), or
        ``None`` to search FPS centres and kNN groups now (same tokens).
        """
        if points.dim() < 2 or points.shape[-1] != 3:
            raise ValueError(f"point_cloud must have shape (*B, N, 3); got {tuple(points.shape)}")
        lead = points.shape[:-2]
        flat = points.reshape(-1, *points.shape[-2:]).float()
        if index is not None:
            index = index.reshape(flat.shape[0], -1)
        tokens, centres = self.tokenizer(self.normalise(flat), index)
        return tokens.reshape(*lead, *tokens.shape[1:]), centres.reshape(*lead, *centres.shape[1:])

    @torch.no_grad()
    def token_index(self, points: torch.Tensor) -> torch.Tensor:
        """``(*B, N, 3)`` world-frame clouds -> their token index ``(*B, L)`` int64."""
        lead = points.shape[:-2]
        flat = points.reshape(-1, *points.shape[-2:]).float()
        index = self.tokenizer.neighbourhoods(self.normalise(flat))
        return index.reshape(*lead, index.shape[-1])


class TokenizeModule(TensorDictModule):
    """:class:`PointTokenize` as a TensorDictModule that also reads an optional cached index.

    ``in_keys`` stay ``[POINT_CLOUD]`` (what an env provides; evaluation tokenizes live);
    when the input also holds :data:`~lift3d_rl.keys.TOKEN_INDEX` (a training batch with the
    token cache, :mod:`lift3d_rl.models.token_cache`), the tokenizer reuses it.
    """

    def __init__(self, tokenize: PointTokenize) -> None:
        super().__init__(tokenize, in_keys=[POINT_CLOUD], out_keys=[TOKENS, CENTERS])

    def forward(self, tensordict, *args, **kwargs):
        index = tensordict.get(TOKEN_INDEX, None) if not args else None
        if index is None:
            return super().forward(tensordict, *args, **kwargs)
        tokens, centres = self.module(tensordict.get(POINT_CLOUD), index)
        out = kwargs.get("tensordict_out")
        out = tensordict if out is None else out
        out.set(TOKENS, tokens)
        out.set(CENTERS, centres)
        return out


class LiftedViT(nn.Module):
    """The backbone's transformer on ``[CLS] + 3D tokens`` with lifted positions.

    Args:
        backbone: a ViT from :func:`build_backbone`.
        positional: :class:`MultiPlaneLifting` or :class:`LearnedPositionalEmbedding`.
        pooling: ``"cls"``, ``"mean"`` or ``"max"`` (the latter two over the 3D tokens).
        class_token: ``"backbone"``: the backbone's ``cls_token`` and position row 0 of its
            ``pos_embed`` (that row cannot train apart from the grid the lifting reads);
            ``"copy"``: own ``cls_token``/``cls_pos`` parameters starting from those values;
            ``"new"``: own parameters drawn as the official ``Lift3dCLIP`` draws them
            (trunc-normal, std 0.02, each). The own parameters start trainable; the
            encoder's :func:`build` sets the flags for its update strategy.
    """

    cls_token: nn.Parameter  # class_token "copy" / "new" only
    cls_pos: nn.Parameter

    def __init__(
        self,
        backbone: VisionTransformer,
        positional: nn.Module,
        *,
        pooling: str = "cls",
        class_token: str = "backbone",
    ) -> None:
        super().__init__()
        _check(pooling, POOLINGS, "pooling")
        _check(class_token, CLASS_TOKENS, "class_token")
        self.backbone = backbone
        self.positional = positional
        self.pooling = pooling
        self.class_token = class_token
        self.embed_dim = int(backbone.embed_dim)
        if class_token == "copy":
            self.cls_token = nn.Parameter(backbone.cls_token.detach().clone())
            self.cls_pos = nn.Parameter(class_position(backbone).detach().clone())
        elif class_token == "new":
            self.cls_token = nn.Parameter(torch.zeros(1, 1, self.embed_dim))
            self.cls_pos = nn.Parameter(torch.zeros(1, 1, self.embed_dim))
            nn.init.trunc_normal_(self.cls_token, std=0.02)
            nn.init.trunc_normal_(self.cls_pos, std=0.02)

    def class_embedding(self) -> torch.Tensor:
        """The class token plus its position, ``(1, 1, D)``."""
        if self.class_token == "backbone":
            return self.backbone.cls_token + class_position(self.backbone)
        return self.cls_token + self.cls_pos

    def positional_embedding(self, centres: torch.Tensor) -> torch.Tensor:
        """``(B, T, 3)`` normalised centres -> ``(B, T, D)`` positional embeddings."""
        return self.positional(centres, positional_grid(self.backbone))

    def forward(self, tokens: torch.Tensor, centres: torch.Tensor,
                extra: torch.Tensor | None = None) -> torch.Tensor:
        """``(*B, T, D)`` tokens and ``(*B, T, 3)`` centres -> ``(*B, D)`` embedding.

        ``extra``: ``(*B, K, D)`` tokens appended to the sequence without a position (a
        task-condition token, :mod:`lift3d_rl.models.conditioning`); mean and max pooling
        leave them out.
        """
        if tokens.shape[-1] != self.embed_dim:
            raise ValueError(f"tokens have width {tokens.shape[-1]}; expected {self.embed_dim}")
        lead = tokens.shape[:-2]
        tokens = tokens.reshape(-1, *tokens.shape[-2:])
        centres = centres.reshape(-1, *centres.shape[-2:])
        vit = self.backbone
        x = tokens + self.positional_embedding(centres)
        cls = self.class_embedding().expand(x.shape[0], -1, -1)
        parts = [cls, x] if extra is None else [cls, x, extra.reshape(-1, *extra.shape[-2:])]
        x = vit.norm(vit.blocks(vit.norm_pre(torch.cat(parts, dim=1))))
        points = x[:, 1 : 1 + tokens.shape[1]]
        if self.pooling == "cls":
            out = x[:, 0]
        elif self.pooling == "mean":
            out = points.mean(dim=1)
        else:
            out = points.amax(dim=1)
        return out.reshape(*lead, self.embed_dim)


class Lift3DEncoder(nn.Module):
    """Point cloud -> embedding (registry contract: ``in_keys``, ``embed_dim``).

    Reads xyz only (``in_keys = [POINT_CLOUD]``); per-point colour is ignored.

    Args:
        tokenize: :class:`PointTokenize`.
        lifted_vit: :class:`LiftedViT`.
    """

    def __init__(self, tokenize: PointTokenize, lifted_vit: LiftedViT) -> None:
        super().__init__()
        self.tokenize = tokenize
        self.lifted_vit = lifted_vit
        self.in_keys = [POINT_CLOUD]
        self.embed_dim = lifted_vit.embed_dim

    @property
    def backbone(self) -> VisionTransformer:
        """The timm ViT (for :func:`lift3d_rl.models.lora.merge_lora` and friends)."""
        return self.lifted_vit.backbone

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """``(*B, N, 3)`` world-frame points (metres) -> ``(*B, embed_dim)``."""
        return self.lifted_vit(*self.tokenize(points))

    def td_modules(self) -> list[TensorDictModule]:
        """The encoder as two TensorDictModules sharing this module's parameters."""
        return [
            TokenizeModule(self.tokenize),
            TensorDictModule(self.lifted_vit, in_keys=[TOKENS, CENTERS], out_keys=[EMBEDDING]),
        ]


def build(cfg: EncoderConfig, env_cfg: ResolvedEnvConfig) -> Lift3DEncoder:
    """Registry entry: build the Lift3D encoder from its config section.

    Args:
        cfg: encoder config (backbone, tokenizer, lifting, update strategy, pooling).
        env_cfg: env config (the crop box for ``normalize="workspace"``).

    Returns:
        The encoder, with the update strategy's ``requires_grad`` flags applied (under
        ``"lora"``: the adapters and ``cfg.lora.train_extra``; an own class token and
        position train under ``"full"`` or when named there).
    """
    _check(cfg.positional_embedding, POSITIONAL_EMBEDDINGS, "positional_embedding")
    _check(cfg.pooling, POOLINGS, "pooling")
    _check(cfg.normalize, NORMALIZATIONS, "normalize")
    _check(cfg.class_token, CLASS_TOKENS, "class_token")
    if getattr(cfg, "use_color", False):
        say("policy.encoder.use_color=true is ignored by the lift3d encoder: its tokenizer "
            "and lifted ViT read xyz positions only (pointnet, pointnet2, dp3_encoder read "
            "colour)")
    if cfg.positional_embedding == "lifted":  # before any download
        _check(cfg.num_planes, tuple(PLANE_SETS), "num_planes")
    extra = list(cfg.lora.train_extra) if cfg.update == "lora" else []
    problems = lora_config_problems(cfg.lora, "policy.encoder.lora") if cfg.update == "lora" else []
    problems += lift3d_problems(cfg)
    if problems:  # before the (possibly downloading) backbone build
        raise ValueError("; ".join(problems))
    lifting = resolve_lifting(cfg)
    backbone = build_backbone(cfg.backbone, pretrained=cfg.pretrained, checkpoint=cfg.checkpoint)
    apply_update_strategy(backbone, cfg.update, cfg.lora)
    dim = int(backbone.embed_dim)
    tokenizer = PointTokenizer(
        dim, num_tokens=cfg.num_tokens, num_stages=cfg.tokenizer_stages, knn=cfg.knn
    )
    tokenizer.centre_schedule(env_cfg.num_points)  # fail at build time, not at the first step
    if cfg.positional_embedding == "lifted":
        positional: nn.Module = MultiPlaneLifting(cfg.num_planes, lifting)
    else:
        positional = LearnedPositionalEmbedding(dim)
    tokenize = PointTokenize(
        tokenizer, normalize=cfg.normalize, crop_low=env_cfg.crop_low, crop_high=env_cfg.crop_high
    )
    lifted = LiftedViT(backbone, positional, pooling=cfg.pooling, class_token=cfg.class_token)
    if cfg.class_token != "backbone":  # the backbone's own class token no longer runs
        backbone.cls_token.requires_grad_(False)
        full = cfg.update == "full"
        lifted.cls_token.requires_grad_(full or "cls_token" in extra)
        lifted.cls_pos.requires_grad_(full or "cls_pos" in extra)
    return Lift3DEncoder(tokenize, lifted)
