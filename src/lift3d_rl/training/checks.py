"""Checks of the training sections (optim, eval, logger, run) and the whole-config checks
of the training and evaluation recipes (:func:`check_bc_config`, :func:`check_eval_config`),
which aggregate every layer's own checks."""

from __future__ import annotations

import importlib.util
import math
import os
from pathlib import Path

from lift3d_rl.checks import (
    at_least,
    choice,
    device_problems,
    fraction,
    optional_at_least,
    raise_problems,
    unique,
    writable_problem,
)
from lift3d_rl.config import (
    BCConfig,
    DataConfig,
    EvalConfig,
    LoggerConfig,
    OptimConfig,
    RunConfig,
)
from lift3d_rl.data.checks import data_problems, dataset_needs_writing
from lift3d_rl.envs.checks import env_problems, task_envs
from lift3d_rl.envs.perturb import perturb_problems
from lift3d_rl.envs.suite import resolve_env_config
from lift3d_rl.models.checks import color_problems, knn_problems, policy_problems
from lift3d_rl.models.conditioning import conditioning_problems
from lift3d_rl.models.token_cache import TOKEN_CACHE_MODES
from lift3d_rl.training.device import COMPILE_MODES, PRECISIONS
from lift3d_rl.training.evaluate import EVAL_MODES
from lift3d_rl.training.logger import BACKENDS
from lift3d_rl.training.optim import OPTIMIZERS, SCHEDULES

__all__ = [
    "check_bc_config",
    "check_eval_config",
    "eval_problems",
    "eval_seed_overlap",
    "logger_problems",
    "optim_problems",
    "run_problems",
]


def optim_problems(cfg: OptimConfig) -> list[str]:
    """Problems of an :class:`~lift3d_rl.config.OptimConfig`."""
    out = [] if isinstance(cfg.lr, int | float) and cfg.lr > 0 and math.isfinite(cfg.lr) \
        else [f"optim.lr={cfg.lr!r}: must be a finite number > 0"]
    if len(cfg.betas) != 2 or not all(0 <= b < 1 for b in cfg.betas):
        out.append(f"optim.betas={list(cfg.betas)!r}: must be two numbers in [0, 1)")
    out += at_least(cfg.weight_decay, 0, "optim.weight_decay")
    out += choice(cfg.optimizer, OPTIMIZERS, "optim.optimizer")
    out += choice(cfg.schedule, SCHEDULES, "optim.schedule")
    out += fraction(cfg.warmup_fraction, "optim.warmup_fraction")
    out += optional_at_least(cfg.warmup_steps, 0, "optim.warmup_steps")
    if cfg.grad_clip is not None and not cfg.grad_clip > 0:
        out.append(f"optim.grad_clip={cfg.grad_clip!r}: must be > 0 or null")
    out += at_least(cfg.batch_size, 1, "optim.batch_size")
    out += at_least(cfg.epochs, 1, "optim.epochs")
    return out + optional_at_least(cfg.max_steps, 1, "optim.max_steps")


def eval_problems(cfg: EvalConfig, prefix: str = "eval") -> list[str]:
    """Problems of an :class:`~lift3d_rl.config.EvalConfig`."""
    out = at_least(cfg.episodes, 1, f"{prefix}.episodes")
    out += at_least(cfg.every_epochs, 1, f"{prefix}.every_epochs")
    out += at_least(cfg.num_envs, 1, f"{prefix}.num_envs")
    out += at_least(cfg.videos, 0, f"{prefix}.videos")
    out += at_least(cfg.torch_threads, 1, f"{prefix}.torch_threads")
    if isinstance(cfg.seed_start, int) and cfg.seed_start < 0:
        out.append(f"{prefix}.seed_start={cfg.seed_start}: must be >= 0 (layout seeds are "
                   "non-negative)")
    out += perturb_problems(cfg.perturb, f"{prefix}.perturb")
    return out + choice(cfg.mode, EVAL_MODES, f"{prefix}.mode")


def logger_problems(cfg: LoggerConfig) -> list[str]:
    """Problems of a :class:`~lift3d_rl.config.LoggerConfig` (back-end known and installed)."""
    out = choice(cfg.backend, BACKENDS, "logger.backend")
    if cfg.backend == "wandb" and importlib.util.find_spec("wandb") is None:
        out.append("logger.backend='wandb': the wandb package is not installed "
                   "(pip install wandb: a dependency of lift3d_rl; or logger.backend=csv)")
    if not cfg.exp_name or "/" in cfg.exp_name:
        out.append(f"logger.exp_name={cfg.exp_name!r}: must be a non-empty name without '/'")
    return out


def run_problems(cfg: RunConfig) -> list[str]:
    """Problems of the :class:`~lift3d_rl.config.RunConfig` fields every recipe shares."""
    out = optional_at_least(cfg.checkpoint_every_steps, 1, "checkpoint_every_steps")
    out += optional_at_least(cfg.torch_threads, 1, "torch_threads")
    out += device_problems(cfg.device, "device")
    out += choice(cfg.precision, PRECISIONS, "precision")
    out += choice(cfg.compile_mode, COMPILE_MODES, "compile_mode")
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
    envs, problems = task_envs(cfg.env)  # one env config per task (lift3d_rl.envs.task_list;
    problems += unique([p for env in envs for p in env_problems(env)])
    problems += unique([p for env in envs
                         for p in data_problems(cfg.data, env, min_val_episodes=1)])
    problems += optim_problems(cfg.optim) + eval_problems(cfg.eval)
    problems += logger_problems(cfg.logger) + policy_problems(cfg.policy) + run_problems(cfg)
    problems += conditioning_problems(cfg.policy)
    problems += choice(cfg.data.token_cache, TOKEN_CACHE_MODES, "data.token_cache")
    problems += unique([p for env in envs for p in knn_problems(cfg.policy.encoder, env)])
    problems += unique([p for env in envs for p in color_problems(cfg.policy.encoder, env)])
    problems += [p for p in [eval_seed_overlap(cfg.data, cfg.eval)] if p]
    if problems:
        raise_problems(problems)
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
    if not problems and any(dataset_needs_writing(env, cfg.data) for env in envs):
        problems += [p for p in [writable_problem(cfg.data.root, "data.root")] if p]
    raise_problems(problems)


def check_eval_config(eval_cfg: EvalConfig, device: str, checkpoint: str | None = None,
                      output_dir: str | os.PathLike | None = None) -> None:
    """Validate an evaluation of a saved checkpoint (``recipes/eval_metaworld.py``).

    Args:
        eval_cfg: the evaluation protocol.
        device: where the policy runs.
        checkpoint: the checkpoint file (must exist; a run directory is resolved to its
            ``best.pt`` first, see :func:`~lift3d_rl.runs.rundir.checkpoint_file`).
        output_dir: where the results JSON (and videos) go (must be writable, so that
            the episodes are not played for nothing).

    Raises:
        ConfigError: listing every invalid option.
    """
    problems = eval_problems(eval_cfg) + device_problems(device, "device")
    if checkpoint is not None and Path(checkpoint).is_dir():
        inside = sorted(str(p) for p in Path(checkpoint).glob("**/*.pt"))
        hint = f"; it holds {inside[:4]}" if inside else "; it holds no .pt file"
        problems.append(f"checkpoint={checkpoint!r}: a directory without checkpoints/best.pt "
                        f"(no evaluation finished in that run?){hint}")
    elif checkpoint is not None and not Path(checkpoint).is_file():
        problems.append(f"checkpoint={checkpoint!r}: no such file")
    if output_dir is not None:
        problems += [p for p in [writable_problem(output_dir, "output")] if p]
    raise_problems(problems)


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
