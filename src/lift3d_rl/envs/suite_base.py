"""The base class of a benchmark suite: its definition, tasks, per-task defaults.

Below the registry (:mod:`lift3d_rl.envs.suite`, which finds a suite's class by name): a
suite's module (:mod:`~lift3d_rl.envs.metaworld`, :mod:`~lift3d_rl.envs.adroit`) imports
only this, so the registry can import the suites it names without the two importing each
other.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar

from lift3d_rl.config import EnvConfig, ResolvedEnvConfig
from lift3d_rl.envs.benchmark import load_benchmark
from lift3d_rl.envs.registry import RESOLVED_FIELDS

__all__ = ["Suite"]


class Suite(ABC):
    """One benchmark suite. Subclasses set :attr:`name` and implement :meth:`make_gym_env`.

    Attributes:
        name: registry key and benchmark-definition name (``conf/envs/<name>.yaml``).
    """

    name: ClassVar[str]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if not isinstance(cls.__dict__.get("name"), str):
            raise TypeError(f"{cls.__name__} must set the class attribute `name: str`")

    @functools.cached_property
    def definition(self) -> dict[str, Any]:
        """The benchmark definition (see :func:`lift3d_rl.envs.load_benchmark`)."""
        return load_benchmark(self.name)

    @property
    def tasks(self) -> tuple[str, ...]:
        """Every task of the suite, in the definition's order."""
        return tuple(self.definition["tasks"])

    def task_name(self, task: str) -> str:
        """The canonical name of ``task``.

        Raises:
            ValueError: unknown task; the message lists the suite's tasks.
        """
        if task not in self.tasks:
            raise ValueError(
                f"unknown {self.name} task {task!r}; expected one of {list(self.tasks)}"
            )
        return task

    def task_defaults(self, task: str) -> dict[str, Any]:
        """EnvConfig values of ``task``: the definition's ``env``, then its ``task_env[task]``.

        A suite without per-task entries (MetaWorld: one box, robot state and horizon for
        every task) accepts any task name here, so custom tasks keep the suite defaults.
        """
        per_task = self.definition.get("task_env") or {}
        if per_task and task not in per_task:
            self.task_name(task)  # raises with the valid names
            raise ValueError(f"{self.name}.yaml has no task_env entry for {task!r}")
        return {**self.definition["env"], **per_task.get(task, {})}

    def resolve(self, cfg: EnvConfig) -> ResolvedEnvConfig:
        """``cfg`` with every ``None`` field of :data:`~.registry.RESOLVED_FIELDS` set to the
        task's default (``cfg`` itself if it is a :class:`ResolvedEnvConfig` already)."""
        missing = [f for f in RESOLVED_FIELDS if getattr(cfg, f) is None]
        if not missing:
            return ResolvedEnvConfig.of(cfg)
        defaults = self.task_defaults(cfg.task)
        absent = [f for f in missing if f not in defaults]
        if absent:
            raise ValueError(
                f"{self.name}.yaml defines no default for {absent} (task {cfg.task!r}); "
                f"set env.{absent[0]}"
            )
        return ResolvedEnvConfig.of(cfg, **{f: _copy(defaults[f]) for f in missing})

    @abstractmethod
    def make_gym_env(
        self, cfg: ResolvedEnvConfig, *, seed: int | None, episode_seeds: Sequence[int] | None
    ) -> Any:
        """The suite's gymnasium env for a resolved ``cfg``, ready for the shared stack.

        Contract: float32 ``Box`` observations whose entries ``cfg.robot_state_indices``
        are the robot state, ``info["success"]`` at every step, the simulator reachable as
        ``env.unwrapped.model``/``.data`` (MuJoCo), ``reset(seed=s)`` giving layout ``s``,
        and ``episode_seeds`` / ``cfg.terminate_on_success`` honoured (subclass
        :class:`~lift3d_rl.envs.stack.TaskGym`).

        Args:
            cfg: resolved config (no ``None`` fields).
            seed: seeds the layout RNG of the following unseeded resets.
            episode_seeds: layout seeds of the next resets, in order.

        Raises:
            ValueError: unknown task or camera (the message lists the valid names).
        """


def _copy(value: Any) -> Any:
    return list(value) if isinstance(value, list | tuple) else value
