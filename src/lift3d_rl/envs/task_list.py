"""Several tasks, one policy: ``env.task=[reach,assembly]`` as plain config helpers.

``EnvConfig.task`` holds one task name (the usual single-task run) or a list of names of
one suite. A list trains ONE policy on the union of the tasks' demonstrations and
evaluates it on every task (:mod:`lift3d_rl.training.multitask`). Everything else in the
library sees one task at a time: :func:`task_configs` splits a multi-task config into
the per-task configs that ``make_env``, ``ensure_demos`` and ``evaluate`` already take.

The name-or-list union is read in one place, :attr:`EnvConfig.tasks
<lift3d_rl.config.EnvConfig.tasks>` (a ``tuple[str, ...]``), and settled once at the config
boundary (:func:`settle_task_list`, and ``as_bc_config`` for training): a one-element list
is the single-task run of that task (:func:`normalize_tasks`), so ``env.task=[reach]`` and
``env.task=reach`` write the same run, and a bad list is refused there. Past it, code takes
``cfg.tasks`` and branches on ``len(tasks) > 1``.

Examples:
    >>> from lift3d_rl.config import EnvConfig
    >>> cfg = EnvConfig(task=["reach", "assembly"])
    >>> cfg.tasks, task_label(cfg)
    (('reach', 'assembly'), 'reach+assembly')
    >>> task_problems(EnvConfig(task=[]))
    ['env.task=[]: name at least one task, e.g. env.task=[reach,assembly]']
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from lift3d_rl.config import EnvConfig
from lift3d_rl.envs.benchmark import BENCHMARKS, load_benchmark
from lift3d_rl.envs.registry import RESOLVED_FIELDS, SUITES
from lift3d_rl.envs.suite import get_suite, resolve_env_config

__all__ = [
    "LABEL_SEP",
    "normalize_tasks",
    "resolve_tasks",
    "settle_task_list",
    "task_configs",
    "task_label",
    "task_problems",
]

LABEL_SEP = "+"  # reach+assembly: the tasks of a multi-task run in titles and tables


def _as_list(task: Any) -> list[Any] | None:
    """``task`` as a plain list when it is a sequence (list, tuple, OmegaConf ListConfig)."""
    if isinstance(task, str) or task is None:
        return None
    try:
        return list(task)
    except TypeError:
        return None


def task_label(cfg: EnvConfig) -> str:
    """``reach`` or ``reach+assembly``: how titles and tables name the run's tasks."""
    return LABEL_SEP.join(cfg.tasks)


def normalize_tasks(cfg: EnvConfig) -> EnvConfig:
    """``cfg`` with ``task`` a ``str`` (one task, also from a one-element list) or a plain
    ``list[str]`` (several); anything else is left for :func:`task_problems` to report."""
    names = _as_list(cfg.task)
    if names is None:
        return cfg
    if len(names) == 1 and isinstance(names[0], str):
        return dataclasses.replace(cfg, task=names[0])
    return dataclasses.replace(cfg, task=names)


def _both_commands(names: Sequence[str], prefix: str) -> str:
    joined = ",".join(names)
    return (f"for one policy on all of them write '{prefix}.task=[{joined}]' (quoted, in "
            f"brackets); for one policy per task sweep with -m {prefix}.task={joined}")


def _suite_of_task(task: str, suite: str) -> str | None:
    """Another suite whose benchmark definition lists ``task`` (for the mixed-suite hint)."""
    for other in BENCHMARKS:
        if other != suite and task in load_benchmark(other).get("tasks", []):
            return other
    return None


def task_problems(cfg: EnvConfig, prefix: str = "env") -> list[str]:
    """Problems of ``cfg.task`` as a task name or a task list (before anything is built).

    A string with commas, an empty list, a non-string entry, a duplicate, a task of
    another suite (one policy trains on one suite's tasks) or an unknown task (the
    message lists the suite's tasks). Unknown suites are left to ``env_problems``.
    """
    task = cfg.task
    if isinstance(task, str):
        if "," in task:
            parts = [t.strip() for t in task.split(",") if t.strip()]
            return [f"{prefix}.task={task!r}: one task name, or a list; "
                    + _both_commands(parts, prefix)]
        return []
    names = _as_list(task)
    if names is None:
        return [f"{prefix}.task={task!r}: a task name or a list of task names"]
    if not names:
        return [f"{prefix}.task=[]: name at least one task, e.g. {prefix}.task=[reach,assembly]"]
    bad = [t for t in names if not isinstance(t, str) or not t]
    if bad:
        return [f"{prefix}.task={names!r}: every entry must be a task name; got {bad!r}"]
    if cfg.suite not in SUITES:
        return []  # env_problems names the valid suites
    suite = get_suite(cfg.suite)
    out, canonical = [], []
    for t in names:
        try:
            canonical.append(suite.task_name(t))
        except ValueError as err:
            other = _suite_of_task(t, cfg.suite)
            if other is not None:
                out.append(f"{prefix}.task: {t!r} is a task of suite {other!r}, not of "
                           f"{cfg.suite!r}; one policy trains on tasks of one suite "
                           f"({prefix}.suite={cfg.suite}): run each suite separately")
            else:
                out.append(f"{prefix}.task: {err}")
    dupes = sorted({t for t in canonical if canonical.count(t) > 1})
    if dupes:
        out.append(f"{prefix}.task={names!r}: {dupes} listed more than once; name each task once")
    return out


def task_configs(cfg: EnvConfig) -> list[EnvConfig]:
    """One resolved single-task config per task of ``cfg`` (``[resolved cfg]`` for one task).

    Each takes its own suite defaults (e.g. its horizon) where ``cfg`` leaves a field
    ``None``; the settings ``cfg`` fixes are shared by all.
    """
    return [resolve_env_config(dataclasses.replace(cfg, task=t)) for t in cfg.tasks]


_CONFLICT_FIX = {
    "camera": "set env.camera",
    "crop_low": "set env.crop_low and env.crop_high (one policy normalises points with one box)",
    "crop_high": "set env.crop_low and env.crop_high (one policy normalises points with one box)",
}


def resolve_tasks(cfg: EnvConfig) -> EnvConfig:
    """A multi-task config with the suite defaults that every task shares filled in.

    ``max_episode_steps`` may differ (each task is evaluated on its own horizon; it stays
    ``None`` then). The policy sees one observation layout, so a robot state, camera or
    crop box that differs between the tasks is an error.

    Raises:
        ValueError: the tasks' defaults disagree; the message names the values and the fix.
    """
    names = list(cfg.tasks)
    if len(names) == 1:
        return resolve_env_config(cfg)
    per_task = task_configs(cfg)
    fields: dict[str, Any] = {}
    for f in sorted(RESOLVED_FIELDS, key=lambda f: f != "robot_state_indices"):  # sizes first
        if getattr(cfg, f) is not None:
            continue
        values = [getattr(c, f) for c in per_task]
        if all(v == values[0] for v in values):
            fields[f] = values[0]
            continue
        if f == "max_episode_steps":
            continue
        if f == "robot_state_indices":
            sizes = {t: len(v) for t, v in zip(names, values, strict=True)}
            if len(set(sizes.values())) > 1:
                raise ValueError(
                    f"env.task={names}: the tasks' robot states differ in size {sizes}; one "
                    "policy needs one observation size: train one policy per task with -m "
                    f"env.task={','.join(names)}")
            fix = "set env.robot_state_indices"
        else:
            fix = _CONFLICT_FIX[f]
        shown = dict(zip(names, values, strict=True))
        raise ValueError(f"env.task={names}: the tasks' default env.{f} differ {shown}; {fix}, "
                         f"or train one policy per task with -m env.task={','.join(names)}")
    return dataclasses.replace(cfg, **fields)


def settle_task_list(cfg: EnvConfig, prefix: str = "env") -> tuple[EnvConfig, list[str]]:
    """The config boundary for a task list as the user wrote it (``env.task=[a,b]``).

    A task name is returned as it is (its checks are the env's). A list is checked
    (:func:`task_problems`), a one-element list becomes its name, and the suite defaults
    its tasks share are filled in (:func:`resolve_tasks`).

    Returns:
        ``(cfg, problems)``: the settled config, or ``cfg`` unchanged with the problems
        (the caller raises them).
    """
    if isinstance(cfg.task, str):
        return cfg, []
    problems = task_problems(cfg, prefix)
    if problems:
        return cfg, problems
    try:
        return resolve_tasks(normalize_tasks(cfg)), []
    except ValueError as err:
        return cfg, [str(err)]
