"""Evaluation workers that live for a whole run instead of one evaluation.

Starting a ``ParallelEnv`` costs seconds per evaluation (processes, MuJoCo models, GL
contexts: 12 s on a quiet 2-core machine, ~40 s loaded); a run evaluates 10 times.
Inside ``with EvalWorkers():`` (what :func:`~lift3d_rl.training.run.train` opens when
``eval.persistent_workers`` is true), :func:`~lift3d_rl.training.evaluate.evaluate` takes
its envs from the pool: built and started on the first evaluation, *rewound* (not
rebuilt) for the next ones, closed when the block ends, normally, on an error or on
Ctrl-C (and at interpreter exit as a last resort), so no worker process outlives it.

Rewinding puts every worker in the state of a freshly built one: its
:class:`~lift3d_rl.training.eval_envs.EpisodeSeedTag` counter restarts and its env's queue
of layout seeds is set back to the worker's seeds (``set_episode_seeds``, which
:class:`~lift3d_rl.envs.stack.TaskGym` provides). Each evaluation then plays exactly the
seeds, in the order, that fresh workers would: the same success, returns and actions. An
env without ``set_episode_seeds`` cannot be rewound; the pool then builds fresh workers
for it each time, as without the pool.

Examples:
    >>> with EvalWorkers() as pool:  # doctest: +SKIP
    ...     for epoch in range(3):
    ...         evaluate(policy, env_cfg, eval_cfg)  # workers start once
"""

from __future__ import annotations

import contextvars
import dataclasses
import os
import weakref
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.batched_envs import BatchedEnvBase

from lift3d_rl.envs.perturb import active_factors

_ACTIVE: contextvars.ContextVar[EvalWorkers | None] = contextvars.ContextVar(
    "lift3d_rl_eval_workers", default=None)


def active() -> EvalWorkers | None:
    """The pool of the enclosing ``with EvalWorkers():`` block (``None`` outside one)."""
    return _ACTIVE.get()


def _seed_queue_owner(env: Any) -> Any | None:
    """The object under ``env`` (TorchRL wrappers, gymnasium wrappers) that defines
    ``set_episode_seeds``, or ``None``."""
    import gymnasium as gym

    obj = env
    for _ in range(64):
        if obj is None:
            return None
        if callable(getattr(type(obj), "set_episode_seeds", None)):
            return obj
        if isinstance(obj, TransformedEnv):
            obj = obj.base_env
        elif "_env" in vars(obj):  # a TorchRL GymWrapper
            obj = vars(obj)["_env"]
        elif isinstance(obj, gym.Wrapper):
            obj = obj.env
        else:
            return None
    return None


class EvalWorkerEnv(TransformedEnv):
    """One evaluation worker's env: the suite env, its seed tag, and :meth:`rewind_episodes`.

    Args:
        env: the env built by the factory with ``episode_seeds=seeds``.
        tag: the worker's :class:`~lift3d_rl.training.eval_envs.EpisodeSeedTag`.
        seeds: the layout seeds this worker plays, in order.
    """

    def __init__(self, env: EnvBase, tag: Any, seeds: Sequence[int]) -> None:
        super().__init__(env, tag)
        self.episode_seed_list = [int(s) for s in seeds]

    def cue_episodes(self, seeds: Sequence[int]) -> bool:
        """Play ``seeds`` at the next resets (a video pass); :meth:`rewind_episodes` after
        it restores the worker's own. False when the env cannot do it."""
        owner = _seed_queue_owner(self.base_env)
        if owner is None:
            return False
        owner.set_episode_seeds([int(s) for s in seeds])
        return True

    def rewind_episodes(self) -> bool:
        """Replay the worker's seeds from the first; False when the env cannot do it."""
        owner = _seed_queue_owner(self.base_env)
        if owner is None:
            return False
        owner.set_episode_seeds(self.episode_seed_list)
        transforms = self.transform if hasattr(self.transform, "transforms") else [self.transform]
        for t in transforms:
            rewind = getattr(t, "rewind", None)
            if callable(rewind):
                rewind()
        return True


def rewind(env: EnvBase) -> bool:
    """Rewind every worker of ``env`` (a pooled eval env, with its policy transforms)."""
    base = env
    while type(base) is TransformedEnv:  # the policy's transforms (a plain wrapper)
        base = base.base_env
    if isinstance(base, BatchedEnvBase):
        if base.is_closed:
            return False
        return all(base.rewind_episodes())
    if isinstance(base, EvalWorkerEnv):
        return base.rewind_episodes()
    return False


class EnvKey(NamedTuple):
    """What makes two evaluations' envs interchangeable (:func:`env_key`)."""

    env: str  # repr of the env config, with the evaluation's terminate_on_success
    seeds: tuple[int, ...]
    workers: int
    parallel: bool
    factory: Any
    policy: int  # id of the policy, whose env_transforms the env carries
    perturb: str | None  # repr of eval.perturb when a factor is on, else None


def _perturb_key(cfg: Any) -> str | None:
    perturb = getattr(cfg, "perturb", None)
    if perturb is None:
        return None
    return repr(perturb) if active_factors(perturb) else None


def env_key(env_cfg: Any, cfg: Any, seeds: Sequence[int], env_factory: Any,
            policy: Any) -> EnvKey:
    """What makes two evaluations' envs interchangeable: the env config (with the eval's
    ``terminate_on_success``), the seeds, the number of workers, serial/parallel, the env
    factory, the policy (whose ``env_transforms`` the env carries) and the perturbation."""
    return EnvKey(repr(dataclasses.replace(env_cfg, terminate_on_success=cfg.stop_on_success)),
                  tuple(int(s) for s in seeds), max(1, min(cfg.num_envs, len(seeds))),
                  bool(cfg.parallel), env_factory, id(policy), _perturb_key(cfg))


def _close_all(envs: dict) -> None:
    for env in list(envs.values()):
        try:
            env.close(raise_if_closed=False)
        except Exception:  # noqa: BLE001 - closing the rest matters more
            pass
    envs.clear()


class EvalWorkers:
    """A run's evaluation envs, kept between evaluations (a context manager).

    One env (with its workers) per distinct evaluation: env config, seeds, number of
    workers, serial/parallel, env factory and policy. ``enabled=False`` makes the block a
    no-op (every evaluation builds and closes its own workers).

    Args:
        enabled: keep envs at all.
        max_workers: most workers kept together (an env of ``n`` workers counts ``n``);
            beyond it the least recently used envs are closed (a task list evaluated with
            many ``ParallelEnv`` workers per task would otherwise keep every task's
            processes alive). Default: 16, or the number of cores when larger.
    """

    def __init__(self, enabled: bool = True, max_workers: int | None = None) -> None:
        self.enabled = enabled
        self.max_workers = max_workers if max_workers is not None else max(16, os.cpu_count() or 1)
        self._envs: dict[EnvKey, EnvBase] = {}
        self._token: contextvars.Token | None = None
        self.started = 0  # envs built (a test and benchmark counter)
        self._finalizer = weakref.finalize(self, _close_all, self._envs)

    def __enter__(self) -> EvalWorkers:
        if self.enabled:
            self._token = _ACTIVE.set(self)
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.close()
        finally:
            if self._token is not None:
                _ACTIVE.reset(self._token)
                self._token = None

    def acquire(self, key: EnvKey, build: Callable[[], EnvBase]) -> EnvBase:
        """The started env for ``key`` (:func:`env_key`), rewound; ``build()`` makes it the
        first time (the eval env with the policy's transforms) and whenever a kept one
        cannot be rewound."""
        env = self._envs.pop(key, None)  # re-inserted last: the most recently used
        if env is not None:
            if rewind(env):
                self._envs[key] = env
                return env
            env.close(raise_if_closed=False)
        self._evict(room_for=key.workers)
        env = build()
        self.started += 1
        base = env.base_env if type(env) is TransformedEnv else env
        if isinstance(base, BatchedEnvBase) and base.is_closed:
            base.start()  # spawn the workers now: their start-up is not rollout time
        if rewind(env):  # only envs that can be rewound are kept
            self._envs[key] = env
        return env

    def _evict(self, room_for: int) -> None:
        """Close the least recently used envs until ``room_for`` more workers fit."""
        while self._envs and sum(k.workers for k in self._envs) + room_for > self.max_workers:
            oldest = next(iter(self._envs))
            self._envs.pop(oldest).close(raise_if_closed=False)

    def in_process_env(self, env_cfg: Any, env_factory: Any, policy: Any) -> EnvBase | None:
        """A kept one-worker env, in this process, of ``env_cfg`` (its
        ``terminate_on_success`` as given), ``env_factory`` and ``policy``, with no
        perturbation; ``None`` if there is none (video recording reuses it)."""
        want = repr(env_cfg)
        for key, env in self._envs.items():
            if (key.env == want and key.workers == 1 and key.factory is env_factory
                    and key.policy == id(policy) and key.perturb is None):
                return env
        return None

    def holds(self, env: EnvBase) -> bool:
        """True when ``env`` belongs to the pool (the caller must not close it)."""
        return any(e is env for e in self._envs.values())

    def discard(self, env: EnvBase) -> None:
        """Drop ``env`` from the pool and close it (a worker of it died: not reusable)."""
        for key in [k for k, e in self._envs.items() if e is env]:
            _close_all({key: self._envs.pop(key)})

    def close(self) -> None:
        """Close every env and its workers (idempotent)."""
        _close_all(self._envs)
