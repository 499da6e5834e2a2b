"""Checks of the ``policy`` section (:class:`~lift3d_rl.config.PolicyConfig`), read from the
models' own registries (encoders, backbones, heads, liftings, update strategies), so a new
entry is valid everywhere at once."""

from __future__ import annotations

from pathlib import Path

from lift3d_rl.checks import at_least, choice, fraction
from lift3d_rl.config import DiffusionConfig, EncoderConfig, EnvConfig, PolicyConfig
from lift3d_rl.geometry import NORMALIZATIONS
from lift3d_rl.models.backbones import BACKBONES
from lift3d_rl.models.diffusion import COLOR_HISTORY_PROBLEM, PREDICTION_TYPES, SCHEDULERS
from lift3d_rl.models.encoders import ENCODERS
from lift3d_rl.models.encoders.lift3d import (
    CLASS_TOKENS,
    LIFTING_CHOICES,
    POOLINGS,
    POSITIONAL_EMBEDDINGS,
    lift3d_problems,
)
from lift3d_rl.models.heads import HEADS
from lift3d_rl.models.lifting import PLANE_SETS
from lift3d_rl.models.lora import UPDATE_STRATEGIES, lora_config_problems
from lift3d_rl.models.policy import POLICIES

__all__ = ["CHECKPOINT_ENCODERS", "COLOR_ENCODERS", "checkpoint_problems", "color_problems",
           "diffusion_problems", "knn_problems", "policy_problems", "tokenizer_stage_points"]

# the encoders that read per-point colour with policy.encoder.use_color (the others ignore it)
COLOR_ENCODERS = ("pointnet", "pointnet_lite", "pointnet2", "dp3_encoder")


def policy_problems(cfg: PolicyConfig) -> list[str]:
    """Problems of a :class:`~lift3d_rl.config.PolicyConfig` (registry names, sizes)."""
    enc, pre = cfg.encoder, "policy.encoder"
    out = choice(enc.name, ENCODERS, f"{pre}.name")
    if enc.name in ("lift3d", "pointnet", "pointnet_lite", "pointnet2", "dp3_encoder"):
        out += choice(enc.normalize, NORMALIZATIONS, f"{pre}.normalize")
    if enc.name == "lift3d":
        out += choice(enc.backbone, BACKBONES, f"{pre}.backbone")
        out += choice(enc.num_planes, PLANE_SETS, f"{pre}.num_planes")
        out += choice(enc.lifting, LIFTING_CHOICES, f"{pre}.lifting")
        out += choice(enc.positional_embedding, POSITIONAL_EMBEDDINGS,
                       f"{pre}.positional_embedding")
        out += choice(enc.pooling, POOLINGS, f"{pre}.pooling")
        out += choice(enc.update, UPDATE_STRATEGIES, f"{pre}.update")
        out += choice(enc.tokenizer_stages, (1, 2, 3, 4), f"{pre}.tokenizer_stages")
        out += at_least(enc.num_tokens, 1, f"{pre}.num_tokens")
        out += at_least(enc.knn, 1, f"{pre}.knn")
        out += choice(enc.class_token, CLASS_TOKENS, f"{pre}.class_token")
        out += lift3d_problems(enc, pre)
    if enc.update == "lora":
        out += lora_config_problems(enc.lora, f"{pre}.lora")
    if enc.checkpoint is not None and not Path(enc.checkpoint).is_file():
        out.append(f"{pre}.checkpoint={enc.checkpoint!r}: no such file")
    out += checkpoint_problems(enc, pre)
    out += choice(cfg.head.name, HEADS, "policy.head.name")
    if not all(isinstance(h, int) and h >= 1 for h in cfg.head.hidden):
        out.append(f"policy.head.hidden={list(cfg.head.hidden)!r}: widths must be >= 1")
    out += fraction(cfg.head.dropout, "policy.head.dropout")
    out += choice(cfg.name, POLICIES, "policy.name")
    if cfg.name == "diffusion" and enc.use_color and enc.name in COLOR_ENCODERS:
        out.append(COLOR_HISTORY_PROBLEM)
    return out + (diffusion_problems(cfg.diffusion) if cfg.name == "diffusion" else [])


def color_problems(enc: EncoderConfig, env: EnvConfig, prefix: str = "policy.encoder"
                   ) -> list[str]:
    """A colour-reading encoder asked for colour needs an env that renders it."""
    if enc.use_color and enc.name in COLOR_ENCODERS and not env.point_rgb:
        return [f"{prefix}.use_color=true: {enc.name} reads per-point colour, which the env "
                "does not emit; set env.point_rgb=true (a lit RGB render) or "
                f"{prefix}.use_color=false"]
    return []


def diffusion_problems(cfg: DiffusionConfig, pre: str = "policy.diffusion") -> list[str]:
    """Problems of a :class:`~lift3d_rl.config.DiffusionConfig` (steps, schedule, U-Net)."""
    out = choice(cfg.scheduler, SCHEDULERS, f"{pre}.scheduler")
    out += choice(cfg.prediction_type, PREDICTION_TYPES, f"{pre}.prediction_type")
    for name in ("obs_steps", "action_steps", "train_timesteps", "inference_steps",
                 "step_embed_dim", "kernel_size", "groups"):
        out += at_least(getattr(cfg, name), 1, f"{pre}.{name}")
    if out:
        return out
    if cfg.horizon < cfg.obs_steps - 1 + cfg.action_steps:
        out.append(f"{pre}.horizon={cfg.horizon}: must cover obs_steps - 1 + action_steps = "
                   f"{cfg.obs_steps - 1 + cfg.action_steps} actions")
    if cfg.inference_steps > cfg.train_timesteps:
        out.append(f"{pre}.inference_steps={cfg.inference_steps}: more than train_timesteps="
                   f"{cfg.train_timesteps}")
    if not cfg.down_dims or not all(isinstance(d, int) and d >= 1 and d % cfg.groups == 0
                                    for d in cfg.down_dims):
        out.append(f"{pre}.down_dims={list(cfg.down_dims)!r}: a non-empty list of widths "
                   f"divisible by groups={cfg.groups}")
    elif cfg.horizon % 2 ** (len(cfg.down_dims) - 1):
        out.append(f"{pre}.horizon={cfg.horizon}: must be divisible by "
                   f"{2 ** (len(cfg.down_dims) - 1)} (the U-Net halves it "
                   f"{len(cfg.down_dims) - 1} times)")
    if cfg.kernel_size % 2 == 0:
        out.append(f"{pre}.kernel_size={cfg.kernel_size}: must be odd")
    if not cfg.state_mlp or not all(isinstance(w, int) and w >= 1 for w in cfg.state_mlp):
        out.append(f"{pre}.state_mlp={list(cfg.state_mlp)!r}: a non-empty list of widths >= 1")
    return out + fraction(cfg.ema_max_decay, f"{pre}.ema_max_decay", closed=True)


CHECKPOINT_ENCODERS: tuple[str, ...] = ("lift3d", "image_vit", "r3m", "vc1")
"""The encoders that load ``policy.encoder.checkpoint`` (a pretrained 2D backbone); the
point-cloud baselines train from scratch and have no file to read."""


def checkpoint_problems(enc: EncoderConfig, prefix: str = "policy.encoder") -> list[str]:
    """``checkpoint`` set for an encoder that does not load one."""
    if enc.checkpoint is not None and enc.name not in CHECKPOINT_ENCODERS:
        return [f"{prefix}.checkpoint={enc.checkpoint!r}: the {enc.name!r} encoder has no "
                f"pretrained weights and never reads it (only {list(CHECKPOINT_ENCODERS)} "
                f"do); drop {prefix}.checkpoint or pick one of those encoders"]
    return []


def tokenizer_stage_points(num_points: int, num_tokens: int, stages: int) -> list[int]:
    """Points each Lift3D tokenizer stage groups its neighbours from (its input cloud).

    Mirrors :meth:`lift3d_rl.models.tokenizer.PointTokenizer.centre_schedule`: stage ``s``
    keeps ``num_tokens * 2 ** (stages - 1 - s)`` centres (capped by its input).

    Examples:
        >>> tokenizer_stage_points(1024, 128, 3)
        [1024, 512, 256]
    """
    inputs, prev = [], num_points
    for s in range(stages):
        inputs.append(prev)
        prev = min(num_tokens * 2 ** (stages - 1 - s), prev)
    return inputs


def knn_problems(enc: EncoderConfig, env: EnvConfig, prefix: str = "policy.encoder") -> list[str]:
    """``knn`` larger than the points of a tokenizer stage (the tokenizer would clamp it)."""
    if enc.name != "lift3d":
        return []
    values = (env.num_points, enc.num_tokens, enc.tokenizer_stages, enc.knn)
    if not all(isinstance(v, int) and v >= 1 for v in values) or enc.tokenizer_stages > 4:
        return []
    if enc.num_tokens > env.num_points:
        return []  # the tokenizer refuses this when it is built (a cloud too small)
    inputs = tokenizer_stage_points(env.num_points, enc.num_tokens, enc.tokenizer_stages)
    if enc.knn > min(inputs):
        stage = inputs.index(min(inputs)) + 1
        return [f"{prefix}.knn={enc.knn}: more than the {min(inputs)} points tokenizer stage "
                f"{stage} of {enc.tokenizer_stages} groups from (env.num_points="
                f"{env.num_points}, {prefix}.num_tokens={enc.num_tokens}); use "
                f"{prefix}.knn<={min(inputs)}"]
    return []
