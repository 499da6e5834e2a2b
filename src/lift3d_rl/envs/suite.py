"""Benchmark suites behind one ``make_env(cfg)``: the registry, per-task defaults, specs.

A suite is a simulator benchmark (MetaWorld, Adroit, ...). Each one is

* a benchmark definition, ``lift3d_rl/conf/envs/<name>.yaml`` (``envs/<name>.yaml`` at the
  repository root): tasks, table groups, cameras, the env defaults (``env``) and per-task
  overrides (``task_env``: horizon, crop box, robot-state indices), demonstrations;
* a :class:`~lift3d_rl.envs.suite_base.Suite` subclass in its own module, whose only
  simulator-specific job is :meth:`~lift3d_rl.envs.suite_base.Suite.make_gym_env`: the
  suite's gymnasium env with float32 observations, ``info["success"]``, seeded layouts
  (:class:`~lift3d_rl.envs.stack.TaskGym`);
* one line in :data:`SUITES`.

Everything else (GymWrapper, horizon, robot state, depth render, back-projection, crop,
FPS) is the shared stack of :func:`lift3d_rl.envs.stack.make_point_cloud_env`, so every
suite emits the same keys (:mod:`lift3d_rl.keys`) and feeds the same policies.

Examples:
    >>> from lift3d_rl.config import EnvConfig
    >>> from lift3d_rl.envs import make_env, resolve_env_config
    >>> cfg = resolve_env_config(EnvConfig(suite="adroit", task="pen"))
    >>> cfg.max_episode_steps, len(cfg.robot_state_indices)
    (100, 24)
    >>> env = make_env(cfg, seed=0)  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
from collections.abc import Sequence
from typing import Any

from lift3d_rl.config import EnvConfig, ResolvedEnvConfig
from lift3d_rl.envs.registry import SUITES
from lift3d_rl.envs.stack import make_point_cloud_env
from lift3d_rl.envs.suite_base import Suite
from lift3d_rl.keys import ROBOT_STATE

__all__ = [
    "SUITES",
    "EnvSpecs",
    "env_config",
    "env_specs",
    "get_suite",
    "make_env",
    "make_suite_env",
    "resolve_env_config",
]


@functools.cache
def _suite(name: str) -> Suite:
    module_name, cls_name = SUITES[name].split(":")
    return getattr(importlib.import_module(module_name), cls_name)()


def get_suite(name: str) -> Suite:
    """The suite registered as ``name``.

    Raises:
        ValueError: unknown suite; the message lists the registered ones.
    """
    if name not in SUITES:
        raise ValueError(
            f"unknown suite {name!r}; expected one of {sorted(SUITES)} (set env.suite=...)"
        )
    return _suite(name)


def resolve_env_config(cfg: EnvConfig) -> ResolvedEnvConfig:
    """``cfg`` with the suite's per-task defaults filled in, as a :class:`ResolvedEnvConfig`
    (a copy, unless ``cfg`` is a resolved config already).

    Raises:
        ValueError: unknown suite, or a task without defaults (the message lists tasks).
    """
    return get_suite(cfg.suite).resolve(cfg)


def make_env(
    cfg: EnvConfig, *, seed: int | None = None, episode_seeds: Sequence[int] | None = None
) -> Any:
    """The point-cloud ``TransformedEnv`` of ``cfg.suite`` / ``cfg.task``.

    Args:
        cfg: env config; ``None`` fields take the suite's defaults for the task.
        seed: seeds the layout RNG (the following unseeded resets).
        episode_seeds: layout seeds of the next resets, in order (evaluation, demos).

    Returns:
        ``TransformedEnv`` emitting ``robot_state``, ``point_cloud`` ``(num_points, 3)``,
        ``num_valid_points``, ``("next", "success")`` and ``privileged_state`` (the
        simulator's full state, object and goal positions included: for experts and
        checks, never a policy input; there is no ``observation`` key).

    Raises:
        ValueError: unknown suite, task or camera (listing the valid names), bad sizes.
    """
    suite = get_suite(cfg.suite)
    cfg = dataclasses.replace(suite.resolve(cfg), task=suite.task_name(cfg.task))
    return make_point_cloud_env(
        suite.make_gym_env(cfg, seed=seed, episode_seeds=episode_seeds), cfg
    )


def env_config(suite: str, task: str, **fields: Any) -> EnvConfig:
    """``EnvConfig(suite=suite, task=task, **fields)``, naming the valid fields on a typo."""
    try:
        return EnvConfig(suite=suite, task=task, **fields)
    except TypeError as err:
        valid = [f.name for f in dataclasses.fields(EnvConfig)]
        raise TypeError(f"{err}; valid EnvConfig fields are {valid}") from None


def make_suite_env(
    suite: str,
    task: str,
    *,
    seed: int | None = None,
    episode_seeds: Sequence[int] | None = None,
    **env_cfg: Any,
) -> Any:
    """A task of ``suite`` as a TorchRL ``TransformedEnv`` emitting world-frame clouds: the
    builder behind ``make_metaworld_env``, ``make_adroit_env``, ...

    Args:
        suite: a key of :data:`SUITES`.
        task: one of the suite's tasks.
        seed: seeds the layout RNG (the following unseeded resets).
        episode_seeds: layout seeds of the next resets, in order.
        **env_cfg: any other :class:`~lift3d_rl.config.EnvConfig` field: ``camera`` (a
            camera of the task's scene), ``num_points`` (points per cloud after FPS,
            default 1024), ``image_size`` (square depth render side, default 224),
            ``max_episode_steps``, ``crop_low``, ``crop_high``, ``point_rgb``, ...; fields
            left ``None`` take the suite's defaults for the task.

    Returns:
        ``TransformedEnv``; see :mod:`lift3d_rl.envs.stack` for its keys.

    Raises:
        TypeError: a field :class:`~lift3d_rl.config.EnvConfig` does not have (the message
            lists the valid ones).
        ValueError: unknown suite, task or camera (listing the valid names), bad sizes.
    """
    return make_env(env_config(suite, task, **env_cfg), seed=seed, episode_seeds=episode_seeds)


@dataclasses.dataclass(frozen=True)
class EnvSpecs:
    """Sizes a policy and a dataset must agree on, read from a TorchRL env's specs.

    Attributes:
        action_shape: ``env.action_spec.shape`` (e.g. ``(4,)`` MetaWorld, ``(28,)`` door).
        action_low: smallest action bound (over all entries).
        action_high: largest action bound.
        robot_state_shape: shape of the ``robot_state`` observation, None if absent.
    """

    action_shape: tuple[int, ...]
    action_low: float
    action_high: float
    robot_state_shape: tuple[int, ...] | None

    @property
    def action_dim(self) -> int:
        return int(self.action_shape[-1])

    @property
    def state_dim(self) -> int:
        """Robot-state size (0 if the env emits none)."""
        return int(self.robot_state_shape[-1]) if self.robot_state_shape else 0

    @classmethod
    def from_env(cls, env: Any) -> EnvSpecs:
        """Read the specs of a TorchRL env (``action_spec``, ``observation_spec``)."""
        spec = env.action_spec
        low = getattr(getattr(spec, "space", None), "low", None)
        high = getattr(getattr(spec, "space", None), "high", None)
        state = env.observation_spec.get(ROBOT_STATE, None)
        return cls(
            action_shape=tuple(int(s) for s in spec.shape),
            action_low=float(low.min()) if low is not None else float("-inf"),
            action_high=float(high.max()) if high is not None else float("inf"),
            robot_state_shape=None if state is None else tuple(int(s) for s in state.shape),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly form (what dataset metadata stores under ``specs``)."""
        return {
            "action": {
                "shape": list(self.action_shape),
                "low": self.action_low,
                "high": self.action_high,
            },
            "robot_state": {
                "shape": None if self.robot_state_shape is None else list(self.robot_state_shape)
            },
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EnvSpecs:
        state = d["robot_state"]["shape"]
        return cls(
            action_shape=tuple(d["action"]["shape"]),
            action_low=float(d["action"]["low"]),
            action_high=float(d["action"]["high"]),
            robot_state_shape=None if state is None else tuple(state),
        )


def env_specs(cfg: EnvConfig, env_factory: Any = None) -> EnvSpecs:
    """The specs of the env ``cfg`` describes (built once, not reset, then closed).

    Args:
        cfg: env config.
        env_factory: ``make_env``-like callable (tests' toy envs); default :func:`make_env`,
            whose specs are cached per resolved config.
    """
    if env_factory is None or env_factory is make_env:
        return _cached_specs(_frozen(resolve_env_config(cfg)))
    env = env_factory(cfg)
    try:
        return EnvSpecs.from_env(env)
    finally:
        env.close()


def _frozen(cfg: EnvConfig) -> tuple[tuple[str, Any], ...]:
    return tuple(
        (k, tuple(v) if isinstance(v, list) else v) for k, v in dataclasses.asdict(cfg).items()
    )


@functools.lru_cache(maxsize=32)
def _cached_specs(frozen: tuple[tuple[str, Any], ...]) -> EnvSpecs:
    values: dict[str, Any] = {k: list(v) if isinstance(v, tuple) else v for k, v in frozen}
    env = make_env(EnvConfig(**values))
    try:
        return EnvSpecs.from_env(env)
    finally:
        env.close()
