"""MetaWorld v3 as a TorchRL point-cloud environment.

Stack (outermost last)::

    MetaWorldGym (gymnasium wrapper: seeded layouts, float32 obs, optional success-termination)
    -> GymWrapper + SuccessReader            ("observation", "reward", "success", done keys)
    -> StepCounter(max_episode_steps)        ("step_count", truncation at the horizon)
    -> RobotState                            ("robot_state" = observation[:4])
    -> MujocoDepthRender(camera)             ("depth", optional "pixels")
    -> DepthToPointCloud(camera, crop box)   ("point_cloud" per pixel, NaN outside the box)
    -> FarthestPointSample(num_points)       ("point_cloud" (N, 3), "num_valid_points")
    -> ExcludeTransform(depth, pixels)       (unless kept)

Layouts: MetaWorld ignores ``reset(seed=...)``; :class:`MetaWorldGym` re-seeds the task's
own RNG (``seeded_rand_vec=True``) on every seeded reset, so ``env.reset(seed=s)`` always
gives the layout of seed ``s``. ``episode_seeds`` makes consecutive unseeded resets use the
given seeds in order (then the env's RNG continues), which fixes the layouts of demos and
evaluations even under SerialEnv/ParallelEnv and collectors.
"""

from __future__ import annotations

import collections
import sys
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from lift3d_rl import keys
from lift3d_rl.config import EnvConfig
from lift3d_rl.envs.cameras import CAMERAS
from lift3d_rl.envs.gl import configure_mujoco_gl

__all__ = [
    "METAWORLD_TASKS",
    "MetaWorldGym",
    "make_env",
    "make_metaworld_env",
    "make_raw_metaworld",
    "unwrap_metaworld",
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


class MetaWorldGym(gym.Wrapper):
    """Gymnasium wrapper: seeded layouts, float32 observations, clipped float32 actions.

    Args:
        env: a raw MetaWorld env from :func:`make_raw_metaworld`.
        episode_seeds: layout seeds used, in order, by the next unseeded resets.
        terminate_on_success: end the episode (``terminated=True``) at the first success.

    Attributes:
        layout_seed: the seed of the current episode's layout (None if it came from the
            env's running RNG).
    """

    def __init__(
        self,
        env: Any,
        episode_seeds: Sequence[int] | None = None,
        terminate_on_success: bool = False,
    ) -> None:
        super().__init__(env)
        shape = env.observation_space.shape
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape, np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.terminate_on_success = terminate_on_success
        self._pending: collections.deque[int] = collections.deque(
            int(s) for s in (episode_seeds or ())
        )
        self.layout_seed: int | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None and self._pending:
            seed = self._pending.popleft()
        if seed is not None:
            self.env.unwrapped.seed(int(seed))
        self.layout_seed = None if seed is None else int(seed)
        obs, info = self.env.reset()
        return obs.astype(np.float32), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.terminate_on_success and info.get("success", 0.0):
            terminated = True
        return obs.astype(np.float32), float(reward), bool(terminated), bool(truncated), info


def make_metaworld_env(
    task: str,
    *,
    camera: str = "corner",
    num_points: int = 1024,
    image_size: int = 224,
    seed: int | None = None,
    episode_seeds: Sequence[int] | None = None,
    **env_cfg: Any,
) -> Any:
    """A MetaWorld v3 task as a TorchRL ``TransformedEnv`` emitting world-frame clouds.

    Args:
        task: task name without ``-v3`` (see :data:`METAWORLD_TASKS`).
        camera: one of :data:`~lift3d_rl.envs.cameras.CAMERAS`.
        num_points: points per cloud after FPS.
        image_size: square depth render size in pixels.
        seed: seeds the env's layout RNG (and ``env.set_seed`` semantics).
        episode_seeds: layout seeds of the next resets, in order.
        **env_cfg: any other :class:`~lift3d_rl.config.EnvConfig` field
            (``max_episode_steps``, ``crop_low``, ``crop_high``, ``point_rgb``, ...).

    Returns:
        ``TransformedEnv``; see the module docstring for its keys.
    """
    try:
        cfg = EnvConfig(
            task=task, camera=camera, num_points=num_points, image_size=image_size, **env_cfg
        )
    except TypeError as err:
        fields = list(EnvConfig.__dataclass_fields__)
        raise TypeError(f"{err}; valid EnvConfig fields are {fields}") from None
    return make_env(cfg, seed=seed, episode_seeds=episode_seeds)


def make_env(
    cfg: EnvConfig, *, seed: int | None = None, episode_seeds: Sequence[int] | None = None
) -> Any:
    """Build the point-cloud env described by ``cfg`` (see :func:`make_metaworld_env`)."""
    _task_name(cfg.task)
    if cfg.camera not in CAMERAS:
        raise ValueError(f"unknown camera {cfg.camera!r}; expected one of {list(CAMERAS)}")
    if cfg.max_episode_steps <= 0:
        raise ValueError(f"max_episode_steps must be positive; got {cfg.max_episode_steps}")
    raw = make_raw_metaworld(cfg.task, seed=seed)

    from torchrl.envs import ExcludeTransform, GymWrapper, StepCounter, TransformedEnv

    from lift3d_rl.envs.info import SuccessReader
    from lift3d_rl.envs.transforms import (
        DepthToPointCloud,
        FarthestPointSample,
        MujocoDepthRender,
        RobotState,
    )

    gym_env = MetaWorldGym(raw, episode_seeds, terminate_on_success=cfg.terminate_on_success)
    base = GymWrapper(gym_env, device=cfg.device)
    base.set_info_dict_reader(SuccessReader())
    env = TransformedEnv(base, StepCounter(max_steps=cfg.max_episode_steps))
    env.append_transform(RobotState(cfg.robot_state_indices))
    rgb = cfg.render_rgb or cfg.point_rgb
    env.append_transform(
        MujocoDepthRender(cfg.camera, cfg.image_size, rgb=rgb, fast_rgb=cfg.fast_rgb)
    )
    env.append_transform(
        DepthToPointCloud(
            cfg.camera,
            crop_low=cfg.crop_low,
            crop_high=cfg.crop_high,
            rgb_key=keys.PIXELS if cfg.point_rgb else None,
        )
    )
    env.append_transform(FarthestPointSample(cfg.num_points))
    drop = [] if cfg.keep_depth else [keys.DEPTH]
    if rgb and not cfg.render_rgb:
        drop.append(keys.PIXELS)  # rendered only for point_rgb
    if drop:
        env.append_transform(ExcludeTransform(*drop))
    return env


def unwrap_metaworld(env: Any) -> Any:
    """The raw MetaWorld env (``SawyerXYZEnv``) under a TorchRL env from :func:`make_env`.

    Useful for the scripted experts' and evaluators' access to ``tcp_center``,
    ``_get_pos_objects()``, ``model``/``data``. Not available through SerialEnv/ParallelEnv
    (the simulators live in the workers).

    Raises:
        TypeError: ``env`` is not (a TransformedEnv over) a GymWrapper of MetaWorld.
    """
    gym_env = _gym_env_of(env)
    raw = getattr(gym_env, "unwrapped", None)
    if raw is None or not hasattr(raw, "tcp_center"):
        raise TypeError(
            f"expected an env built by lift3d_rl.envs.make_env; got {type(env).__name__} "
            "(batched envs keep their simulators in the workers)"
        )
    return raw


def metaworld_gym(env: Any) -> MetaWorldGym:
    """The :class:`MetaWorldGym` wrapper (``layout_seed``, pending seeds) under ``env``."""
    gym_env = _gym_env_of(env)
    if not isinstance(gym_env, MetaWorldGym):
        raise TypeError(
            f"expected an env built by lift3d_rl.envs.make_env; got {type(env).__name__}"
        )
    return gym_env


def _gym_env_of(env: Any) -> Any:
    """The gymnasium env under a (Transformed) GymWrapper, else None (no attribute probing
    on batched envs, whose ``__getattr__`` fans out to their workers)."""
    from torchrl.envs import GymWrapper, TransformedEnv

    base = env.base_env if isinstance(env, TransformedEnv) else env
    return base._env if isinstance(base, GymWrapper) else None
