"""MetaWorld v3 as a benchmark suite (``envs/metaworld.yaml``) of the shared point-cloud stack.

The suite-specific part is the gymnasium env (:class:`MetaWorldGym` over the
goal-observable v3 env); :func:`lift3d_rl.envs.make_env` puts it under the shared stack
(:mod:`lift3d_rl.envs.stack`): ``robot_state`` = ``privileged_state[:4]`` (end-effector xyz +
gripper), one world-frame workspace box for every task, 200-step episodes.

Layouts: MetaWorld ignores ``reset(seed=...)``; :class:`MetaWorldGym` re-seeds the task's
own RNG (``seeded_rand_vec=True``) on every seeded reset, so ``env.reset(seed=s)`` always
gives the layout of seed ``s``. ``episode_seeds`` makes consecutive unseeded resets use the
given seeds in order (then the env's RNG continues), which fixes the layouts of demos and
evaluations even under SerialEnv/ParallelEnv and collectors.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from lift3d_rl.config import ResolvedEnvConfig
from lift3d_rl.envs.cameras import update_positions
from lift3d_rl.envs.gl import configure_mujoco_gl
from lift3d_rl.envs.stack import TaskGym, gym_env_of, task_gym
from lift3d_rl.envs.suite_base import Suite

__all__ = [
    "METAWORLD_TASKS",
    "STALE_RESET_TASKS",
    "MetaWorldGym",
    "MetaWorldSuite",
    "make_raw_metaworld",
    "metaworld_gym",
    "unwrap_metaworld",
    "fresh_reset_observation",
]

METAWORLD_TASKS: tuple[str, ...] = (
    "assembly", "basketball", "bin-picking", "box-close", "button-press",
    "button-press-topdown", "button-press-topdown-wall", "button-press-wall", "coffee-button",
    "coffee-pull", "coffee-push", "dial-turn", "disassemble", "door-close", "door-lock",
    "door-open", "door-unlock", "drawer-close", "drawer-open", "faucet-close", "faucet-open",
    "hammer", "hand-insert", "handle-press", "handle-press-side", "handle-pull",
    "handle-pull-side", "lever-pull", "peg-insert-side", "peg-unplug-side",
    "pick-out-of-hole", "pick-place", "pick-place-wall", "plate-slide", "plate-slide-back",
    "plate-slide-back-side", "plate-slide-side", "push", "push-back", "push-wall", "reach",
    "reach-wall", "shelf-place", "soccer", "stick-pull", "stick-push", "sweep", "sweep-into",
    "window-close", "window-open",
)  # fmt: skip
"""The 50 MetaWorld v3 tasks, named without the ``-v3`` suffix."""


STALE_RESET_TASKS: tuple[str, ...] = (
    "assembly", "coffee-pull", "coffee-push", "dial-turn", "door-lock", "drawer-open",
    "faucet-open", "lever-pull", "peg-insert-side", "window-close", "window-open",
)  # fmt: skip
"""Tasks whose raw reset leaves positions stale (measured over the 50; see MetaWorldGym)."""


def _task_name(task: str) -> str:
    name = task[: -len("-v3")] if task.endswith("-v3") else task
    if name not in METAWORLD_TASKS:
        raise ValueError(
            f"unknown MetaWorld task {task!r}; expected one of {list(METAWORLD_TASKS)} "
            "(without the -v3 suffix)"
        )
    return name


def make_raw_metaworld(task: str, seed: int | None = None) -> Any:
    """The goal-observable MetaWorld v3 env with fresh, seedable layouts.

    ``_freeze_rand_vec=False`` gives a new layout at every reset and ``seeded_rand_vec=True``
    draws it from the env's own RNG (``env.seed(s)``) instead of the global ``np.random``.
    ``max_path_length`` is lifted so that only the TorchRL ``StepCounter`` ends episodes.
    """
    configure_mujoco_gl()
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE

    name = _task_name(task)
    env = ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[f"{name}-v3-goal-observable"](
        seed=seed, render_mode=None
    )
    env._freeze_rand_vec = False
    env.seeded_rand_vec = True
    env.max_path_length = sys.maxsize
    return env


class MetaWorldGym(TaskGym):
    """:class:`~lift3d_rl.envs.stack.TaskGym` for MetaWorld, which ignores ``reset(seed=...)``:
    a seeded reset re-seeds the task's own layout RNG (``env.unwrapped.seed(s)``) instead.

    Actions are clipped to MetaWorld's ``[-1, 1]^4`` (its scripted experts exceed it).

    After every reset the simulator's positions are recomputed
    (:func:`~lift3d_rl.envs.cameras.update_positions`) and the observation is taken
    again: 11 of the 50 tasks (:data:`STALE_RESET_TASKS`) move an object by editing
    ``model.body_pos`` at the end of ``reset_model`` without a forward pass, so the first
    frame of each episode (the depth render, the object position in the state) otherwise
    shows the object where the previous layout draw put it, up to 20 cm away.
    The physics is untouched: ``mj_step`` recomputes these quantities before it
    integrates (tested bit for bit).

    Args:
        env: a raw MetaWorld env from :func:`make_raw_metaworld`.
        episode_seeds: layout seeds used, in order, by the next unseeded resets.
        terminate_on_success: end the episode (``terminated=True``) at the first success.
    """

    def seeded_reset(
        self, seed: int | None, options: dict[str, Any] | None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            self.env.unwrapped.seed(int(seed))
        _, info = self.env.reset()
        return fresh_reset_observation(self.env.unwrapped), info


def fresh_reset_observation(raw: Any) -> np.ndarray:
    """Bring a just-reset MetaWorld env's derived state up to date; its first observation.

    ``SawyerXYZEnv.reset`` stacks the first frame twice (``obs[18:36] = obs[:18]``) and
    keeps it as ``_prev_obs``; the recomputed observation does the same.
    """
    update_positions(raw.model, raw.data)
    obs = np.asarray(raw._get_obs(), dtype=np.float64)  # also sets raw._prev_obs
    obs[18:36] = obs[:18]
    return obs


class MetaWorldSuite(Suite):
    """MetaWorld v3 (``envs/metaworld.yaml``): one workspace box and horizon for all tasks."""

    name = "metaworld"

    @property
    def tasks(self) -> tuple[str, ...]:
        return METAWORLD_TASKS  # all 50; the benchmark definition lists the paper's 15

    def task_name(self, task: str) -> str:
        return _task_name(task)

    def make_gym_env(
        self, cfg: ResolvedEnvConfig, *, seed: int | None, episode_seeds: Sequence[int] | None
    ) -> MetaWorldGym:
        raw = make_raw_metaworld(cfg.task, seed=seed)
        return MetaWorldGym(raw, episode_seeds, terminate_on_success=cfg.terminate_on_success)


def unwrap_metaworld(env: Any) -> Any:
    """The raw MetaWorld env (``SawyerXYZEnv``) under a TorchRL env from :func:`make_env`.

    Useful for the scripted experts' and evaluators' access to ``tcp_center``,
    ``_get_pos_objects()``, ``model``/``data``. Not available through SerialEnv/ParallelEnv
    (the simulators live in the workers).

    Raises:
        TypeError: ``env`` is not (a TransformedEnv over) a GymWrapper of MetaWorld.
    """
    gym_env = gym_env_of(env)
    raw = getattr(gym_env, "unwrapped", None)
    if raw is None or not hasattr(raw, "tcp_center"):
        raise TypeError(
            f"expected an env built by lift3d_rl.envs.make_env; got {type(env).__name__} "
            "(batched envs keep their simulators in the workers)"
        )
    return raw


def metaworld_gym(env: Any) -> MetaWorldGym:
    """The :class:`MetaWorldGym` wrapper (``layout_seed``, pending seeds) under ``env``."""
    gym_env = task_gym(env)
    if not isinstance(gym_env, MetaWorldGym):
        raise TypeError(
            f"expected a MetaWorld env built by lift3d_rl.envs.make_env; got {type(env).__name__}"
        )
    return gym_env
