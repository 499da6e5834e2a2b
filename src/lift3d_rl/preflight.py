"""Cross-option checks run before any work: sizes, seeds and options that do not fit together.

:mod:`lift3d_rl.validate` checks each option on its own; the checks here compare options
with each other (or with what the env can give), each returning problems that name the
option, its value and the fix:

* ``env.num_points`` against the pixels of one depth image (a cloud is padded to
  ``num_points`` by repeating points: ten million points from a 224 px image only
  fill memory);
* ``policy.encoder.checkpoint`` with an encoder that never reads it;
* ``policy.encoder.knn`` against the points each tokenizer stage has;
* ``eval.seed_start`` against the training demonstrations' layouts;
* seed starts below 0 (gymnasium refuses them at collection, much later).

Examples:
    >>> from lift3d_rl.config import EnvConfig
    >>> size_problems(EnvConfig(image_size=32, num_points=5000))  # doctest: +ELLIPSIS
    ['env.num_points=5000: more than the 1024 pixels of one 32 x 32 depth image...']
"""

from __future__ import annotations

from typing import Any

from lift3d_rl.config import DataConfig, EncoderConfig, EnvConfig, EvalConfig

__all__ = [
    "CHECKPOINT_ENCODERS",
    "checkpoint_problems",
    "eval_seed_overlap",
    "frames_problems",
    "knn_problems",
    "seed_problems",
    "size_problems",
    "task_problems",
    "tokenizer_stage_points",
]

CHECKPOINT_ENCODERS: tuple[str, ...] = ("lift3d", "image_vit", "r3m", "vc1")
"""The encoders that load ``policy.encoder.checkpoint`` (a pretrained 2D backbone); the
point-cloud baselines train from scratch and have no file to read."""


def size_problems(env: EnvConfig, prefix: str = "env") -> list[str]:
    """``num_points`` must not exceed the pixels of one ``image_size`` x ``image_size`` image."""
    size, n = env.image_size, env.num_points
    if not (isinstance(size, int) and isinstance(n, int) and size >= 1 and n >= 1):
        return []  # reported by the single-option checks
    pixels = size * size
    if n > pixels:
        return [f"{prefix}.num_points={n}: more than the {pixels} pixels of one {size} x {size} "
                f"depth image (each pixel gives at most one point; the rest would be padding "
                f"copies); lower {prefix}.num_points or raise {prefix}.image_size"]
    return []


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


def _train_seeds(data: DataConfig) -> range:
    """Seeds the training demonstrations may use (episodes + retries)."""
    return range(data.train_seed_start,
                 data.train_seed_start + data.train_episodes + data.max_retries + 1)


def eval_seed_overlap(data: DataConfig, ev: EvalConfig) -> str | None:
    """Why ``eval``'s layouts are among the training demonstrations' layouts, or ``None``."""
    values = (data.train_seed_start, data.train_episodes, data.max_retries, ev.seed_start,
              ev.episodes)
    if not all(isinstance(v, int) for v in values) or ev.episodes < 1:
        return None
    train = _train_seeds(data)
    evals = range(ev.seed_start, ev.seed_start + ev.episodes)
    if evals.start < train.stop and train.start < evals.stop:
        return (f"eval.seed_start={ev.seed_start}: evaluation seeds {evals.start}.."
                f"{evals.stop - 1} overlap the training demonstrations' seeds {train.start}.."
                f"{train.stop - 1} (data.train_seed_start + train_episodes + max_retries): "
                "the policy would be scored on layouts it was trained on; move eval.seed_start "
                f"(default 100000) to {train.stop} or above")
    return None


def seed_problems(data: DataConfig | None = None, ev: EvalConfig | None = None) -> list[str]:
    """Seed starts must be >= 0 (gymnasium's ``reset(seed=)`` refuses negative seeds)."""
    fields = [("data", data, n) for n in ("train_seed_start", "val_seed_start")] if data else []
    fields += [("eval", ev, "seed_start")] if ev else []
    out = []
    for section, cfg, name in fields:
        value: Any = getattr(cfg, name)
        if isinstance(value, int) and value < 0:
            out.append(f"{section}.{name}={value}: must be >= 0 (layout seeds are "
                       "non-negative)")
    return out


def task_problems(env: EnvConfig, prefix: str = "env") -> list[str]:
    """An unknown task name (one task; lists are checked by :mod:`lift3d_rl.multitask`)."""
    if not isinstance(env.task, str):
        return []
    from lift3d_rl.envs.suite import get_suite

    try:
        get_suite(env.suite).task_name(env.task)
    except ValueError as err:
        return [f"{prefix}.task={env.task!r}: {err}"]
    return []


def frames_problems(frames: Any, prefix: str = "frames") -> list[str]:
    """Sizes and counts of a stage-1 :class:`~lift3d_rl.config.FramesConfig`, and its task
    names (rendered sources), before any frame is rendered."""
    out = []
    for name, low in (("image_size", 1), ("every", 1), ("max_steps", 1), ("train_episodes", 1),
                      ("val_episodes", 0), ("seed_start", 0), ("val_seed_start", 0)):
        value = getattr(frames, name, None)
        if isinstance(value, int) and value < low:
            out.append(f"{prefix}.{name}={value}: must be >= {low}")
    if getattr(frames, "source", None) == "metaworld":
        from lift3d_rl.envs.suite import get_suite

        suite = get_suite("metaworld")
        for task in frames.tasks or []:
            try:
                suite.task_name(task)
            except ValueError as err:
                out.append(f"{prefix}.tasks: {err}")
    return out
