"""One validation pass over a whole config, before any rollout, collection or training.

Every option a run will read is checked here, up front, and every problem is reported at
once, each naming its option, its value and what is allowed: an ``eval.episodes=0`` or a
misspelt ``optim.schedule`` must not surface after an hour of demo collection or
training. The checks read the registries themselves (encoders, backbones, heads,
schedules, logger back-ends, evaluation modes), so a new entry is valid everywhere at once.

Examples:
    >>> from lift3d_rl.config import BCConfig
    >>> cfg = BCConfig()
    >>> cfg.eval.episodes, cfg.optim.schedule = 0, "cosin"
    >>> check_bc_config(cfg)  # doctest: +SKIP
    Traceback (most recent call last):
    ConfigError: 2 invalid options (nothing was run):
      eval.episodes=0: must be >= 1
      optim.schedule='cosin': unknown; expected one of ['constant', 'cosine']
"""

from __future__ import annotations

import importlib.util
import math
import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from lift3d_rl.config import (
    BCConfig,
    CollectConfig,
    DataConfig,
    DiffusionConfig,
    EnvConfig,
    EvalConfig,
    LoggerConfig,
    OptimConfig,
    PolicyConfig,
    RunConfig,
)

__all__ = [
    "ConfigError",
    "check_bc_config",
    "check_collect_config",
    "check_eval_config",
    "data_problems",
    "env_problems",
    "writable_problem",
]


class ConfigError(ValueError):
    """Invalid config options; the message lists every one with its value and the fix."""

    def __init__(self, problems: Sequence[str]) -> None:
        self.problems = list(problems)
        n = len(self.problems)
        head = "an invalid option" if n == 1 else f"{n} invalid options"
        super().__init__(f"{head} (nothing was run):\n  " + "\n  ".join(self.problems))


def _raise(problems: Iterable[str]) -> None:
    found = [p for p in problems if p]
    if found:
        raise ConfigError(found)


def _at_least(value: Any, low: int | float, option: str) -> list[str]:
    if value is None or isinstance(value, bool) or not isinstance(value, int | float) \
            or not value >= low:
        return [f"{option}={value!r}: must be >= {low}"]
    return []


def _optional_at_least(value: Any, low: int, option: str) -> list[str]:
    if value is None or (isinstance(value, int) and not isinstance(value, bool) and value >= low):
        return []
    return [f"{option}={value!r}: must be >= {low} or null"]


def _fraction(value: float, option: str, *, closed: bool = False) -> list[str]:
    ok = isinstance(value, int | float) and (0 <= value <= 1 if closed else 0 <= value < 1)
    return [] if ok else [f"{option}={value!r}: must be in [0, 1{']' if closed else ')'}"]


def _choice(value: Any, choices: Iterable[Any], option: str) -> list[str]:
    valid = sorted(choices, key=str)
    return [] if value in valid else [f"{option}={value!r}: unknown; expected one of {valid}"]


def _device(value: str, option: str) -> list[str]:
    import torch

    try:
        dev = torch.device(value)
    except (RuntimeError, TypeError) as err:
        return [f"{option}={value!r}: not a torch device ({err})"]
    if dev.type == "cuda" and not torch.cuda.is_available():
        return [f"{option}={value!r}: CUDA is not available on this machine; use {option}=cpu"]
    return []


def writable_problem(path: str | os.PathLike, option: str) -> str | None:
    """Why ``path`` (a directory to create or write into) is not writable, or ``None``.

    Probes the nearest existing ancestor by creating (and deleting) a temporary file:
    permission bits alone are wrong for root and for read-only mounts.
    """
    target = Path(path).absolute()
    existing = target
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        return f"{option}={str(path)!r}: {existing} is a file, not a directory"
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as err:
        return (f"{option}={str(path)!r}: cannot write into {existing} ({err.strerror or err}); "
                f"point {option} at a writable directory")
    return None


def env_problems(cfg: EnvConfig, prefix: str = "env") -> list[str]:
    """Problems of an :class:`~lift3d_rl.config.EnvConfig` (suite and task, sizes, crop box,
    device), with the suite's per-task defaults filled in first."""
    from lift3d_rl.envs.suite import resolve_env_config

    try:
        cfg = resolve_env_config(cfg)
    except ValueError as err:
        return [f"{prefix}.suite={cfg.suite!r}, {prefix}.task={cfg.task!r}: {err}"]
    out = _at_least(cfg.image_size, 1, f"{prefix}.image_size")
    out += _at_least(cfg.num_points, 1, f"{prefix}.num_points")
    out += _at_least(cfg.max_episode_steps, 1, f"{prefix}.max_episode_steps")
    for name in ("crop_low", "crop_high"):
        corner = getattr(cfg, name)
        if len(corner) != 3 or not all(isinstance(v, int | float) and math.isfinite(v)
                                       for v in corner):
            out.append(f"{prefix}.{name}={list(corner)!r}: must be 3 finite numbers (metres)")
    if not out and any(lo >= hi for lo, hi in zip(cfg.crop_low, cfg.crop_high, strict=True)):
        out.append(f"{prefix}.crop_low={list(cfg.crop_low)} / {prefix}.crop_high="
                   f"{list(cfg.crop_high)}: low must be < high on every axis")
    if not cfg.robot_state_indices or any(i < 0 for i in cfg.robot_state_indices):
        out.append(f"{prefix}.robot_state_indices={list(cfg.robot_state_indices)!r}: must be "
                   "a non-empty list of indices >= 0")
    return out + _device(cfg.device, f"{prefix}.device")


def data_problems(cfg: DataConfig, env: EnvConfig | None = None, *,
                  min_val_episodes: int = 0, prefix: str = "data") -> list[str]:
    """Problems of a :class:`~lift3d_rl.config.DataConfig` (counts, seed ranges, filter).

    Args:
        cfg: the data section.
        env: the env section (``max_episode_steps`` bounds ``min_success_steps``).
        min_val_episodes: 1 for training (the validation loss needs held-out demos).
        prefix: option prefix in messages.
    """
    out = _at_least(cfg.train_episodes, 1, f"{prefix}.train_episodes")
    out += _at_least(cfg.val_episodes, min_val_episodes, f"{prefix}.val_episodes")
    if min_val_episodes and out and out[-1].startswith(f"{prefix}.val_episodes"):
        out[-1] += " (training reports the loss on held-out demos)"
    out += _at_least(cfg.max_retries, 0, f"{prefix}.max_retries")
    out += _at_least(cfg.min_success_steps, 0, f"{prefix}.min_success_steps")
    out += _optional_at_least(cfg.episode_steps, 1, f"{prefix}.episode_steps")
    if env is not None:
        from lift3d_rl.envs.suite import resolve_env_config

        try:
            env = resolve_env_config(env)  # the task's horizon
        except ValueError:
            env = None  # reported by env_problems
    if env is not None and cfg.min_success_steps > env.max_episode_steps >= 1:
        out.append(f"{prefix}.min_success_steps={cfg.min_success_steps}: more than the "
                   f"{env.max_episode_steps} steps of an episode (env.max_episode_steps); "
                   "no episode could pass")
    if out:
        return out
    # Seeds each split may use at most; the ranges must not overlap.
    train = range(cfg.train_seed_start,
                  cfg.train_seed_start + cfg.train_episodes + cfg.max_retries + 1)
    val = range(cfg.val_seed_start, cfg.val_seed_start + cfg.val_episodes + cfg.max_retries + 1)
    if cfg.val_episodes > 0 and train.start < val.stop and val.start < train.stop:
        out.append(f"{prefix}.val_seed_start={cfg.val_seed_start}: train seeds {train.start}.."
                   f"{train.stop - 1} and val seeds {val.start}..{val.stop - 1} (episodes + "
                   "max_retries) overlap; move data.val_seed_start")
    return out


def _dataset_needs_writing(env: EnvConfig, data: DataConfig) -> bool:
    from lift3d_rl.data.storage import dataset_dir, is_complete

    return data.collect_if_missing and not is_complete(dataset_dir(env, data))


def optim_problems(cfg: OptimConfig) -> list[str]:
    """Problems of an :class:`~lift3d_rl.config.OptimConfig`."""
    from lift3d_rl.training.optim import SCHEDULES

    out = [] if isinstance(cfg.lr, int | float) and cfg.lr > 0 and math.isfinite(cfg.lr) \
        else [f"optim.lr={cfg.lr!r}: must be a finite number > 0"]
    if len(cfg.betas) != 2 or not all(0 <= b < 1 for b in cfg.betas):
        out.append(f"optim.betas={list(cfg.betas)!r}: must be two numbers in [0, 1)")
    out += _at_least(cfg.weight_decay, 0, "optim.weight_decay")
    from lift3d_rl.training.optim import OPTIMIZERS

    out += _choice(cfg.optimizer, OPTIMIZERS, "optim.optimizer")
    out += _choice(cfg.schedule, SCHEDULES, "optim.schedule")
    out += _fraction(cfg.warmup_fraction, "optim.warmup_fraction")
    out += _optional_at_least(cfg.warmup_steps, 0, "optim.warmup_steps")
    if cfg.grad_clip is not None and not cfg.grad_clip > 0:
        out.append(f"optim.grad_clip={cfg.grad_clip!r}: must be > 0 or null")
    out += _at_least(cfg.batch_size, 1, "optim.batch_size")
    out += _at_least(cfg.epochs, 1, "optim.epochs")
    return out + _optional_at_least(cfg.max_steps, 1, "optim.max_steps")


def eval_problems(cfg: EvalConfig, prefix: str = "eval") -> list[str]:
    """Problems of an :class:`~lift3d_rl.config.EvalConfig`."""
    from lift3d_rl.training.evaluate import EVAL_MODES

    out = _at_least(cfg.episodes, 1, f"{prefix}.episodes")
    out += _at_least(cfg.every_epochs, 1, f"{prefix}.every_epochs")
    out += _at_least(cfg.num_envs, 1, f"{prefix}.num_envs")
    out += _at_least(cfg.videos, 0, f"{prefix}.videos")
    out += _at_least(cfg.torch_threads, 1, f"{prefix}.torch_threads")
    if getattr(cfg, "perturb", None) is not None:
        from lift3d_rl.envs.perturb import perturb_problems

        out += perturb_problems(cfg.perturb, f"{prefix}.perturb")
    return out + _choice(cfg.mode, EVAL_MODES, f"{prefix}.mode")


def logger_problems(cfg: LoggerConfig) -> list[str]:
    """Problems of a :class:`~lift3d_rl.config.LoggerConfig` (back-end known and installed)."""
    from lift3d_rl.training.logger import BACKENDS

    out = _choice(cfg.backend, BACKENDS, "logger.backend")
    if cfg.backend == "wandb" and importlib.util.find_spec("wandb") is None:
        out.append("logger.backend='wandb': the wandb package is not installed "
                   "(pip install 'lift3d_rl[wandb]', or logger.backend=csv)")
    if not cfg.exp_name or "/" in cfg.exp_name:
        out.append(f"logger.exp_name={cfg.exp_name!r}: must be a non-empty name without '/'")
    return out


def policy_problems(cfg: PolicyConfig) -> list[str]:
    """Problems of a :class:`~lift3d_rl.config.PolicyConfig` (registry names, sizes)."""
    from lift3d_rl.geometry import NORMALIZATIONS
    from lift3d_rl.models.backbones import BACKBONES
    from lift3d_rl.models.encoders import ENCODERS
    from lift3d_rl.models.heads import HEADS

    enc, pre = cfg.encoder, "policy.encoder"
    out = _choice(enc.name, ENCODERS, f"{pre}.name")
    if enc.name in ("lift3d", "pointnet", "pointnet_lite", "pointnet2", "dp3_encoder"):
        out += _choice(enc.normalize, NORMALIZATIONS, f"{pre}.normalize")
    if enc.name == "lift3d":
        from lift3d_rl.models.encoders.lift3d import (
            CLASS_TOKENS,
            LIFTING_CHOICES,
            POOLINGS,
            POSITIONAL_EMBEDDINGS,
            lift3d_problems,
        )
        from lift3d_rl.models.lifting import PLANE_SETS
        from lift3d_rl.models.lora import UPDATE_STRATEGIES

        out += _choice(enc.backbone, BACKBONES, f"{pre}.backbone")
        out += _choice(enc.num_planes, PLANE_SETS, f"{pre}.num_planes")
        out += _choice(enc.lifting, LIFTING_CHOICES, f"{pre}.lifting")
        out += _choice(enc.positional_embedding, POSITIONAL_EMBEDDINGS,
                       f"{pre}.positional_embedding")
        out += _choice(enc.pooling, POOLINGS, f"{pre}.pooling")
        out += _choice(enc.update, UPDATE_STRATEGIES, f"{pre}.update")
        out += _choice(enc.tokenizer_stages, (1, 2, 3, 4), f"{pre}.tokenizer_stages")
        out += _at_least(enc.num_tokens, 1, f"{pre}.num_tokens")
        out += _at_least(enc.knn, 1, f"{pre}.knn")
        out += _choice(enc.class_token, CLASS_TOKENS, f"{pre}.class_token")
        out += lift3d_problems(enc, pre)
    if enc.update == "lora":
        from lift3d_rl.models.lora import lora_config_problems

        out += lora_config_problems(enc.lora, f"{pre}.lora")
    if enc.checkpoint is not None and not Path(enc.checkpoint).is_file():
        out.append(f"{pre}.checkpoint={enc.checkpoint!r}: no such file")
    out += _choice(cfg.head.name, HEADS, "policy.head.name")
    if not all(isinstance(h, int) and h >= 1 for h in cfg.head.hidden):
        out.append(f"policy.head.hidden={list(cfg.head.hidden)!r}: widths must be >= 1")
    out += _fraction(cfg.head.dropout, "policy.head.dropout")
    from lift3d_rl.models.policy import POLICIES

    out += _choice(cfg.name, POLICIES, "policy.name")
    return out + (diffusion_problems(cfg.diffusion) if cfg.name == "diffusion" else [])


def diffusion_problems(cfg: DiffusionConfig, pre: str = "policy.diffusion") -> list[str]:
    """Problems of a :class:`~lift3d_rl.config.DiffusionConfig` (steps, schedule, U-Net)."""
    from lift3d_rl.models.diffusion import PREDICTION_TYPES, SCHEDULERS

    out = _choice(cfg.scheduler, SCHEDULERS, f"{pre}.scheduler")
    out += _choice(cfg.prediction_type, PREDICTION_TYPES, f"{pre}.prediction_type")
    for name in ("obs_steps", "action_steps", "train_timesteps", "inference_steps",
                 "step_embed_dim", "kernel_size", "groups"):
        out += _at_least(getattr(cfg, name), 1, f"{pre}.{name}")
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
    return out + _fraction(cfg.ema_max_decay, f"{pre}.ema_max_decay", closed=True)


def run_problems(cfg: RunConfig) -> list[str]:
    """Problems of the :class:`~lift3d_rl.config.RunConfig` fields every recipe shares."""
    out = _optional_at_least(cfg.checkpoint_every_steps, 1, "checkpoint_every_steps")
    out += _optional_at_least(cfg.torch_threads, 1, "torch_threads")
    out += _device(cfg.device, "device")
    from lift3d_rl.training.device import PRECISIONS

    out += _choice(cfg.precision, PRECISIONS, "precision")
    if cfg.resume and cfg.resume != "auto":
        out += [p for p in [writable_problem(cfg.resume, "resume")] if p]
    else:
        root = cfg.run_dir or os.path.join("runs", cfg.logger.exp_name or "_")
        out += [p for p in [writable_problem(root, "run_dir")] if p]
    return out


def check_bc_config(cfg: BCConfig) -> None:
    """Validate every option of a behaviour-cloning run (before anything is built).

    Raises:
        ConfigError: listing every invalid option, its value and what is allowed.
    """
    envs, problems = _task_envs(cfg.env)  # one env config per task (lift3d_rl.multitask)
    problems += _unique([p for env in envs for p in env_problems(env)])
    problems += _unique([p for env in envs
                         for p in data_problems(cfg.data, env, min_val_episodes=1)])
    problems += optim_problems(cfg.optim) + eval_problems(cfg.eval)
    problems += logger_problems(cfg.logger) + policy_problems(cfg.policy) + run_problems(cfg)
    if problems:
        _raise(problems)
    from lift3d_rl.envs.suite import resolve_env_config

    horizons = [resolve_env_config(env).max_episode_steps for env in envs]  # each task's
    steps = cfg.data.train_episodes * sum(horizons)
    if cfg.optim.batch_size > steps:
        horizon = horizons[0] if len(horizons) == 1 else f"({' + '.join(map(str, horizons))})"
        problems.append(
            f"optim.batch_size={cfg.optim.batch_size}: larger than the training split (at most "
            f"data.train_episodes={cfg.data.train_episodes} x env.max_episode_steps="
            f"{horizon} = {steps} steps); lower optim.batch_size or collect "
            "more episodes"
        )
    if not problems and any(_dataset_needs_writing(env, cfg.data) for env in envs):
        problems += [p for p in [writable_problem(cfg.data.root, "data.root")] if p]
    _raise(problems)


def _unique(problems: list[str]) -> list[str]:
    return list(dict.fromkeys(problems))


def _task_envs(env: EnvConfig) -> tuple[list[EnvConfig], list[str]]:
    """``([env], [])`` for one task; one config per task of a task list (with the problems
    of the list itself: empty, duplicates, unknown or other-suite tasks, conflicting
    defaults). The caller raises when the second item is not empty."""
    from lift3d_rl.multitask import is_multitask, resolve_tasks, task_configs, task_problems

    problems = task_problems(env)
    if problems or not is_multitask(env):
        return ([] if problems else [env]), problems
    try:
        return task_configs(resolve_tasks(env)), []
    except ValueError as err:
        return [], [str(err)]


def check_collect_config(cfg: CollectConfig) -> None:
    """Validate a collection config (env, data, and that ``data.root`` is writable).

    Raises:
        ConfigError: listing every invalid option.
    """
    if not isinstance(cfg.env.task, str):  # training takes task lists; collection: tasks=
        _raise([f"env.task={cfg.env.task!r}: collection takes one task; for several use "
                "tasks=[a,b] or -m env.task=a,b"])
    problems = env_problems(cfg.env) + data_problems(cfg.data, cfg.env)
    if not problems:
        problems += [p for p in [writable_problem(cfg.data.root, "data.root")] if p]
    _raise(problems)


def check_eval_config(eval_cfg: EvalConfig, device: str, checkpoint: str | None = None,
                      output_dir: str | os.PathLike | None = None) -> None:
    """Validate an evaluation of a saved checkpoint (``recipes/eval_metaworld.py``).

    Args:
        eval_cfg: the evaluation protocol.
        device: where the policy runs.
        checkpoint: the checkpoint file (must exist; a run directory is resolved to its
            ``best.pt`` first, see :func:`~lift3d_rl.training.evaluate_checkpoint.checkpoint_file`).
        output_dir: where the results JSON (and videos) go (must be writable, so that
            the episodes are not played for nothing).

    Raises:
        ConfigError: listing every invalid option.
    """
    problems = eval_problems(eval_cfg) + _device(device, "device")
    if checkpoint is not None and Path(checkpoint).is_dir():
        inside = sorted(str(p) for p in Path(checkpoint).glob("**/*.pt"))
        hint = f"; it holds {inside[:4]}" if inside else "; it holds no .pt file"
        problems.append(f"checkpoint={checkpoint!r}: a directory without checkpoints/best.pt "
                        f"(no evaluation finished in that run?){hint}")
    elif checkpoint is not None and not Path(checkpoint).is_file():
        problems.append(f"checkpoint={checkpoint!r}: no such file")
    if output_dir is not None:
        problems += [p for p in [writable_problem(output_dir, "output")] if p]
    _raise(problems)
