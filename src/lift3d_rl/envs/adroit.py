"""Adroit hand tasks (gymnasium-robotics) as a benchmark suite (``envs/adroit.yaml``).

Tasks ``door``, ``hammer``, ``pen`` and ``relocate`` are the gymnasium ids
``AdroitHand<Task>-v1`` (``...Sparse-v1`` with ``sparse_reward=True``) of
gymnasium-robotics 1.4.2. The suite-specific part is the gymnasium env (:class:`AdroitGym`
over ``gym.make(id)``); :func:`lift3d_rl.envs.make_env` puts it under the shared
point-cloud stack (:mod:`lift3d_rl.envs.stack`) with the task's horizon, crop box and
robot-state entries from ``envs/adroit.yaml`` (``task_env``).

Cameras are looked up by name in the task's model (``fixed``, ``vil_camera``; pen also has
``view_1`` ... ``view_5``); clouds are back-projected with the camera's real pose into the
world frame. Each task's crop box drops the table top (z = 0) and the floor (z = -1) and
keeps the hand, the object and its goal marker.

Seeding: gymnasium-robotics draws each reset's layout (door position, nail-board height,
pen target orientation, ball and target positions) from the env's ``np_random``, which
``env.reset(seed=s)`` re-seeds, so equal seeds give equal initial states. ``seed`` at
construction seeds the RNG for the following unseeded resets.

``success`` is ``info["success"]`` (``numpy.bool_`` for door, hammer and pen, ``bool`` for
relocate), reported at every step; the episode counts as solved if it is True on any step
(``terminate_on_success`` ends it there).

The simulator state (qpos, qvel and the task's layout: door, board, target pen or ball
positions) is read and restored through the env's own ``get_env_state`` /
``set_env_state`` (:func:`get_adroit_state`, :func:`set_adroit_state`), which is how
recorded demonstrations are replayed (:mod:`lift3d_rl.data.demos.minari`).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lift3d_rl.config import ResolvedEnvConfig
from lift3d_rl.envs.benchmark import load_benchmark
from lift3d_rl.envs.gl import configure_mujoco_gl
from lift3d_rl.envs.stack import TaskGym, gym_env_of
from lift3d_rl.envs.suite_base import Suite

__all__ = [
    "ADROIT_GYM_IDS",
    "ADROIT_TASKS",
    "AdroitGym",
    "AdroitSuite",
    "adroit_cameras",
    "adroit_crop_box",
    "adroit_state_dict",
    "adroit_task_name",
    "get_adroit_state",
    "load_adroit_benchmark",
    "make_raw_adroit",
    "set_adroit_state",
    "unwrap_adroit",
]

ADROIT_GYM_IDS: dict[str, str] = {
    "door": "AdroitHandDoor-v1",
    "hammer": "AdroitHandHammer-v1",
    "pen": "AdroitHandPen-v1",
    "relocate": "AdroitHandRelocate-v1",
}
"""Task name -> gymnasium id (dense reward; the sparse ids add ``Sparse`` before ``-v1``)."""

ADROIT_TASKS: tuple[str, ...] = tuple(ADROIT_GYM_IDS)
"""The four Adroit tasks."""


class AdroitGym(TaskGym):
    """:class:`~lift3d_rl.envs.stack.TaskGym` over an Adroit env (which honours
    ``reset(seed=...)``), plus the gymnasium-robotics ``initial_state_dict`` reset option."""


class AdroitSuite(Suite):
    """Adroit (``envs/adroit.yaml``): horizon, crop box and robot state per task."""

    name = "adroit"

    def make_gym_env(
        self, cfg: ResolvedEnvConfig, *, seed: int | None, episode_seeds: Sequence[int] | None
    ) -> AdroitGym:
        raw = make_raw_adroit(cfg.task, max_episode_steps=cfg.max_episode_steps)
        env = AdroitGym(raw, episode_seeds, terminate_on_success=cfg.terminate_on_success)
        if seed is not None:
            raw.reset(seed=int(seed))  # seeds np_random for the following unseeded resets
        return env


def adroit_task_name(task: str) -> str:
    """``task`` if it is an Adroit task.

    Raises:
        ValueError: it is not (the message lists the tasks).
    """
    if task not in ADROIT_GYM_IDS:
        raise ValueError(f"unknown Adroit task {task!r}; expected one of {list(ADROIT_TASKS)}")
    return task


@functools.cache
def _suite() -> AdroitSuite:
    return AdroitSuite()


def load_adroit_benchmark() -> dict[str, Any]:
    """``load_benchmark("adroit")``: tasks, groups, cameras, ``env``, ``task_env``, ``demos``."""
    return load_benchmark("adroit")


def adroit_crop_box(task: str) -> tuple[list[float], list[float]]:
    """The default world-frame crop box ``(low, high)`` of a task, in metres."""
    defaults = _suite().task_defaults(adroit_task_name(task))
    return [float(v) for v in defaults["crop_low"]], [float(v) for v in defaults["crop_high"]]


def make_raw_adroit(task: str, *, max_episode_steps: int = 200, sparse_reward: bool = False) -> Any:
    """The gymnasium Adroit env of ``task`` as gymnasium-robotics makes it (float64
    observations, ``TimeLimit`` at ``max_episode_steps``, no rendering).

    Args:
        task: one of :data:`ADROIT_TASKS`.
        max_episode_steps: gymnasium ``TimeLimit`` horizon.
        sparse_reward: use the ``...Sparse-v1`` id.
    """
    configure_mujoco_gl()
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    gym_id = ADROIT_GYM_IDS[adroit_task_name(task)]
    if sparse_reward:
        gym_id = gym_id.replace("-v1", "Sparse-v1")
    return gym.make(gym_id, max_episode_steps=max_episode_steps, render_mode=None)


def adroit_cameras(env_or_model: Any) -> list[str]:
    """Camera names of an Adroit ``mujoco.MjModel`` or of an env from :func:`make_adroit_env`."""
    import mujoco

    model = env_or_model if hasattr(env_or_model, "ncam") else unwrap_adroit(env_or_model).model
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


def unwrap_adroit(env: Any) -> Any:
    """The raw gymnasium-robotics Adroit env (``model``, ``data``, site/body ids) under a
    TorchRL env from :func:`make_adroit_env` (not through SerialEnv/ParallelEnv).

    Raises:
        TypeError: ``env`` is not (a TransformedEnv over) a GymWrapper of an Adroit env.
    """
    gym_env = gym_env_of(env)
    raw = getattr(gym_env, "unwrapped", None)
    if raw is None or type(raw).__module__.split(".")[-1] not in {
        f"adroit_{t}" for t in ADROIT_TASKS
    }:
        raise TypeError(
            f"expected an env built by lift3d_rl.envs.make_adroit_env; got {type(env).__name__} "
            "(batched envs keep their simulators in the workers)"
        )
    return raw


def get_adroit_state(raw: Any) -> dict[str, np.ndarray]:
    """The simulator state of a raw Adroit env that its ``set_env_state`` accepts.

    ``get_env_state`` returns extra entries for hammer (``target_pos``) and relocate
    (``hand_qpos``, ``palm_pos``) that ``set_env_state`` rejects; they are dropped here.
    """
    state = raw.get_env_state()
    return {k: np.asarray(state[k], dtype=np.float64) for k in raw._state_space.spaces}


def adroit_state_dict(raw: Any, state: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """A recorded state as the env's ``set_env_state`` / ``initial_state_dict`` takes it.

    Args:
        raw: the gymnasium-robotics env (``env.unwrapped``).
        state: ``qpos``, ``qvel`` and the task's layout entries (``door_body_pos``,
            ``board_pos``, ``desired_orien`` or ``obj_pos`` + ``target_pos``); extra
            entries are dropped, values may be float32.

    Raises:
        KeyError: an entry the task needs is missing (named, with the entries given).
        ValueError: an entry has the wrong shape.
    """
    space = raw._state_space.spaces
    missing = [k for k in space if k not in state]
    if missing:
        raise KeyError(f"the recorded state lacks {missing}; it has {sorted(state)}")
    values = {k: np.asarray(state[k], dtype=np.float64).reshape(-1) for k in space}
    bad = {k: v.shape for k, v in values.items() if v.shape != space[k].shape}
    if bad:
        raise ValueError(
            f"recorded state entries have shapes {bad}; the env expects "
            f"{ {k: s.shape for k, s in space.items()} }"
        )
    return values


def set_adroit_state(raw: Any, state: Mapping[str, Any]) -> None:
    """Restore a recorded state through the env's own ``set_env_state`` (see
    :func:`adroit_state_dict` for ``state``)."""
    raw.set_env_state(adroit_state_dict(raw, state))
