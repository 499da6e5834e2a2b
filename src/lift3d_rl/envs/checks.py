"""Checks of the ``env`` section (:class:`~lift3d_rl.config.EnvConfig`), task lists included."""

from __future__ import annotations

import math

from lift3d_rl.checks import at_least, device_problems
from lift3d_rl.config import EnvConfig
from lift3d_rl.envs.suite import resolve_env_config
from lift3d_rl.envs.task_list import is_multitask, resolve_tasks, task_configs, task_problems

__all__ = ["env_problems", "task_envs"]


def env_problems(cfg: EnvConfig, prefix: str = "env") -> list[str]:
    """Problems of an :class:`~lift3d_rl.config.EnvConfig` (suite and task, sizes, crop box,
    device), with the suite's per-task defaults filled in first."""
    try:
        cfg = resolve_env_config(cfg)
    except ValueError as err:
        return [f"{prefix}.suite={cfg.suite!r}, {prefix}.task={cfg.task!r}: {err}"]
    out = at_least(cfg.image_size, 1, f"{prefix}.image_size")
    out += at_least(cfg.num_points, 1, f"{prefix}.num_points")
    out += at_least(cfg.max_episode_steps, 1, f"{prefix}.max_episode_steps")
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
    return out + device_problems(cfg.device, f"{prefix}.device")


def task_envs(env: EnvConfig) -> tuple[list[EnvConfig], list[str]]:
    """``([env], [])`` for one task; one config per task of a task list (with the problems
    of the list itself: empty, duplicates, unknown or other-suite tasks, conflicting
    defaults). The caller raises when the second item is not empty."""
    problems = task_problems(env)
    if problems or not is_multitask(env):
        return ([] if problems else [env]), problems
    try:
        return task_configs(resolve_tasks(env)), []
    except ValueError as err:
        return [], [str(err)]
