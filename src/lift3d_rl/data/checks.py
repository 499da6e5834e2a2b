"""Checks of the ``data`` section (:class:`~lift3d_rl.config.DataConfig`) and of a whole
collection config (:func:`check_collect_config`: env and data)."""

from __future__ import annotations

from typing import Any

from lift3d_rl.checks import at_least, optional_at_least, raise_problems, writable_problem
from lift3d_rl.config import CollectConfig, DataConfig, EnvConfig
from lift3d_rl.data.signature import dataset_dir
from lift3d_rl.data.storage import is_complete
from lift3d_rl.envs.checks import env_problems, task_name_problems
from lift3d_rl.envs.suite import get_suite, resolve_env_config

__all__ = ["check_collect_config", "data_problems", "dataset_needs_writing", "frames_problems",
           "seed_problems"]


def data_problems(cfg: DataConfig, env: EnvConfig | None = None, *,
                  min_val_episodes: int = 0, prefix: str = "data") -> list[str]:
    """Problems of a :class:`~lift3d_rl.config.DataConfig` (counts, seed ranges, filter).

    Args:
        cfg: the data section.
        env: the env section (``max_episode_steps`` bounds ``min_success_steps``).
        min_val_episodes: 1 for training (the validation loss needs held-out demos).
        prefix: option prefix in messages.
    """
    out = at_least(cfg.train_episodes, 1, f"{prefix}.train_episodes")
    out += at_least(cfg.val_episodes, min_val_episodes, f"{prefix}.val_episodes")
    if min_val_episodes and out and out[-1].startswith(f"{prefix}.val_episodes"):
        out[-1] += " (training reports the loss on held-out demos)"
    out += at_least(cfg.max_retries, 0, f"{prefix}.max_retries")
    out += at_least(cfg.min_success_steps, 0, f"{prefix}.min_success_steps")
    out += optional_at_least(cfg.episode_steps, 1, f"{prefix}.episode_steps")
    if env is not None:
        try:
            env = resolve_env_config(env)  # the task's horizon
        except ValueError:
            env = None  # reported by env_problems
    if env is not None and cfg.min_success_steps > env.max_episode_steps >= 1:
        out.append(f"{prefix}.min_success_steps={cfg.min_success_steps}: more than the "
                   f"{env.max_episode_steps} steps of an episode (env.max_episode_steps); "
                   "no episode could pass")
    out += seed_problems(cfg, prefix)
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


def dataset_needs_writing(env: EnvConfig, data: DataConfig) -> bool:
    """Whether a run would collect (or import) the dataset: missing and allowed to."""
    return data.collect_if_missing and not is_complete(dataset_dir(env, data))


def check_collect_config(cfg: CollectConfig) -> None:
    """Validate a collection config (env, data, and that ``data.root`` is writable).

    Raises:
        ConfigError: listing every invalid option.
    """
    if not isinstance(cfg.env.task, str):  # training takes task lists; collection: tasks=
        raise_problems([f"env.task={cfg.env.task!r}: collection takes one task; for several use "
                "tasks=[a,b] or -m env.task=a,b"])
    problems = env_problems(cfg.env) + data_problems(cfg.data, cfg.env)
    problems += task_name_problems(cfg.env)
    if not problems:
        problems += [p for p in [writable_problem(cfg.data.root, "data.root")] if p]
    raise_problems(problems)


def seed_problems(data: DataConfig, prefix: str = "data") -> list[str]:
    """Seed starts must be >= 0 (gymnasium's ``reset(seed=)`` refuses negative seeds)."""
    out = []
    for name in ("train_seed_start", "val_seed_start"):
        value = getattr(data, name)
        if isinstance(value, int) and value < 0:
            out.append(f"{prefix}.{name}={value}: must be >= 0 (layout seeds are "
                       "non-negative)")
    return out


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
        suite = get_suite("metaworld")
        for task in frames.tasks or []:
            try:
                suite.task_name(task)
            except ValueError as err:
                out.append(f"{prefix}.tasks: {err}")
    return out
