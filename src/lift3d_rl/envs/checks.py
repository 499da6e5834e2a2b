"""Checks of the ``env`` section (:class:`~lift3d_rl.config.EnvConfig`), task lists included."""

from __future__ import annotations

import math

from lift3d_rl.checks import at_least, device_problems
from lift3d_rl.config import EnvConfig
from lift3d_rl.envs.suite import get_suite, make_env, resolve_env_config
from lift3d_rl.envs.task_list import (
    normalize_tasks,
    resolve_tasks,
    task_configs,
    task_problems,
)

__all__ = ["env_problems", "size_problems", "suite_env_problems", "task_envs",
           "task_name_problems"]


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
    out += size_problems(cfg, prefix)
    return out + device_problems(cfg.device, f"{prefix}.device")


def task_envs(env: EnvConfig) -> tuple[list[EnvConfig], list[str]]:
    """``([env], [])`` for one task; one config per task of a task list (with the problems
    of the list itself: empty, duplicates, unknown or other-suite tasks, conflicting
    defaults). The caller raises when the second item is not empty."""
    problems = task_problems(env)
    if problems:
        return [], problems
    env = normalize_tasks(env)  # [reach]: the single-task run of reach
    if len(env.tasks) == 1:
        return [env], []
    try:
        return task_configs(resolve_tasks(env)), []
    except ValueError as err:
        return [], [str(err)]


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


def task_name_problems(env: EnvConfig, prefix: str = "env") -> list[str]:
    """An unknown task name (one task; lists are checked by :mod:`lift3d_rl.envs.task_list`)."""
    if not isinstance(env.task, str):
        return []
    try:
        get_suite(env.suite).task_name(env.task)
    except ValueError as err:
        return [f"{prefix}.task={env.task!r}: {err}"]
    return []


def suite_env_problems(cfg: EnvConfig, prefix: str = "env") -> list[str]:
    """The task and camera names of a single-task config, checked against the suite itself.

    Camera names are known once the model is loaded, so one env is built (about a second);
    run this where the suite's own envs will be used, before anything is claimed.
    """
    problems = task_name_problems(cfg, prefix)
    if problems or len(cfg.tasks) > 1:
        return problems
    try:
        make_env(cfg).close()
    except ValueError as err:  # an unknown camera, ... (the env names the valid ones)
        return [f"{prefix}.camera={cfg.camera!r}, {prefix}.task={cfg.task!r}: {err}"]
    return []
