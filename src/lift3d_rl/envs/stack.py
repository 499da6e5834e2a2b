"""The point-cloud stack every suite shares, and the gymnasium wrapper suites build on.

:func:`make_point_cloud_env` turns a suite's gymnasium env into the TorchRL env the
policies see (outermost last)::

    TaskGym (suite's gymnasium env: seeded layouts, float32 obs, success termination)
    -> GymWrapper + SuccessReader            ("observation", "reward", "success", done keys)
    -> RenameTransform                       ("observation" -> "privileged_state")
    -> StepCounter(max_episode_steps)        ("step_count", truncation at the horizon)
    -> RobotState(robot_state_indices)       ("robot_state")
    -> MujocoDepthRender(camera)             ("depth", optional "pixels")
    -> DepthToPointCloud(camera, crop box)   ("point_cloud" per pixel, NaN outside the box)
    -> FarthestPointSample(num_points)       ("point_cloud" (N, 3), "num_valid_points")
    -> ExcludeTransform(depth, pixels)       (unless kept)

The suite's state vector (MetaWorld's 39-D: end effector, gripper, object and goal
positions) is *privileged*: a point-cloud policy must find the object in the cloud. It is
kept, for the scripted experts and the replay checks, as ``privileged_state``; no key is
called ``observation``, so a TorchRL module left at its default ``in_keys=["observation"]``
fails loudly instead of training on the privileged state.
"""

from __future__ import annotations

import collections
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from lift3d_rl import keys
from lift3d_rl.config import ResolvedEnvConfig
from lift3d_rl.envs.cameras import camera_id
from lift3d_rl.envs.info import SuccessReader
from lift3d_rl.envs.instructions import task_instruction
from lift3d_rl.envs.registry import RESOLVED_FIELDS
from lift3d_rl.envs.transforms import (
    DepthToPointCloud,
    FarthestPointSample,
    LanguageInstruction,
    MujocoDepthRender,
    RobotState,
)
from lift3d_rl.envs.transforms.fuse import ConcatPointClouds, camera_names

__all__ = ["TaskGym", "make_point_cloud_env", "task_gym"]


class TaskGym(gym.Wrapper):
    """Seeded layouts, float32 observations, clipped float32 actions, success termination.

    ``reset(seed=s)`` gives the layout of seed ``s``; ``episode_seeds`` are used, in order,
    by the next unseeded resets (then the env's own RNG continues). Subclasses change how
    a seed reaches the simulator by overriding :meth:`seeded_reset`.

    Args:
        env: the suite's raw gymnasium env (a MuJoCo env with a ``Box`` action space).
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
        space = env.action_space
        self.action_space = gym.spaces.Box(
            space.low.astype(np.float32), space.high.astype(np.float32), dtype=np.float32
        )
        self.terminate_on_success = terminate_on_success
        self._pending: collections.deque[int] = collections.deque(
            int(s) for s in (episode_seeds or ())
        )
        self.layout_seed: int | None = None

    def set_episode_seeds(self, seeds: Sequence[int]) -> None:
        """Replace the pending layout seeds (a reused evaluation worker replays its list).

        The next reset is then seeded, which reseeds the simulator's RNG: from there the
        env plays exactly as one freshly built with ``episode_seeds=seeds``.
        """
        self._pending = collections.deque(int(s) for s in seeds)

    def seeded_reset(
        self, seed: int | None, options: dict[str, Any] | None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the wrapped env with ``seed`` (gymnasium semantics by default)."""
        return self.env.reset(seed=seed, options=options)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None and self._pending:
            seed = self._pending.popleft()
        self.layout_seed = None if seed is None else int(seed)
        obs, info = self.seeded_reset(self.layout_seed, options)
        return np.asarray(obs, dtype=np.float32), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        low, high = self.action_space.low, self.action_space.high
        action = np.clip(np.asarray(action, dtype=np.float32), low, high)
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.terminate_on_success and bool(info.get("success", False)):
            terminated = True
        obs = np.asarray(obs, dtype=np.float32)
        return obs, float(reward), bool(terminated), bool(truncated), info


def task_gym(env: Any) -> TaskGym:
    """The :class:`TaskGym` (``layout_seed``, pending seeds) under a TorchRL env.

    Raises:
        TypeError: ``env`` was not built by :func:`make_point_cloud_env` (or is batched:
            SerialEnv/ParallelEnv keep their simulators in the workers).
    """
    gym_env = gym_env_of(env)
    while gym_env is not None and not isinstance(gym_env, TaskGym):
        gym_env = getattr(gym_env, "env", None)
    if gym_env is None:
        raise TypeError(
            f"expected an env built by lift3d_rl.envs.make_env; got {type(env).__name__} "
            "(batched envs keep their simulators in the workers)"
        )
    return gym_env


def gym_env_of(env: Any) -> Any:
    """The gymnasium env under a (Transformed) GymWrapper, else None (no attribute probing
    on batched envs, whose ``__getattr__`` fans out to their workers)."""
    from torchrl.envs import GymWrapper, TransformedEnv

    base = env.base_env if isinstance(env, TransformedEnv) else env
    return base._env if isinstance(base, GymWrapper) else None


def _checked_cameras(gym_env: Any, cfg: ResolvedEnvConfig) -> list[str]:
    """The config's cameras, once the config is resolved and the scene has them all."""
    unresolved = [f for f in RESOLVED_FIELDS if getattr(cfg, f) is None]
    if unresolved:
        raise ValueError(f"resolve the env config first (resolve_env_config): {unresolved}")
    if cfg.max_episode_steps <= 0:
        raise ValueError(f"max_episode_steps must be positive; got {cfg.max_episode_steps}")
    cameras = camera_names(cfg.camera)  # several: one fused cloud (world frame)
    try:
        for name in cameras:
            camera_id(gym_env.unwrapped.model, name)  # fail now, listing the cameras
    except ValueError as err:
        raise ValueError(f"{cfg.suite} task {cfg.task!r}: {err}") from None
    if len(cameras) > 1 and cfg.point_rgb:
        raise ValueError("env.point_rgb with several cameras (env.camera a list) is not "
                         "supported; use one camera or env.point_rgb=false")
    return cameras


def _append_fused_cloud(env: Any, cameras: Sequence[str], cfg: ResolvedEnvConfig, *,
                        rgb: bool) -> None:
    """Several cameras: each renders and back-projects on its own (the first one's depth
    and RGB under the usual keys), then the per-pixel clouds are concatenated (sampled
    once, later); the other cameras' depth maps are dropped."""
    from torchrl.envs import ExcludeTransform

    depth_keys = [keys.DEPTH] + [f"{keys.DEPTH}_{c}" for c in cameras[1:]]
    for i, (name, dkey) in enumerate(zip(cameras, depth_keys, strict=True)):
        env.append_transform(MujocoDepthRender(name, cfg.image_size, rgb=rgb and i == 0,
                                               fast_rgb=cfg.fast_rgb, depth_key=dkey))
        env.append_transform(DepthToPointCloud(name, crop_low=cfg.crop_low,
                                               crop_high=cfg.crop_high, depth_key=dkey,
                                               out_key=f"{keys.POINT_CLOUD}_{name}"))
    env.append_transform(ConcatPointClouds([f"{keys.POINT_CLOUD}_{c}" for c in cameras]))
    env.append_transform(ExcludeTransform(*depth_keys[1:]))


def make_point_cloud_env(gym_env: Any, cfg: ResolvedEnvConfig) -> Any:
    """Wrap a suite's gymnasium env into the shared TorchRL point-cloud stack.

    Args:
        gym_env: the suite's env (see :meth:`~lift3d_rl.envs.suite.Suite.make_gym_env`);
            closed here if the stack cannot be built.
        cfg: a resolved env config (no ``None`` fields; see
            :func:`~lift3d_rl.envs.suite.resolve_env_config`); an unresolved one is an error.

    Returns:
        ``TransformedEnv``; see the module docstring for its keys.

    Raises:
        ValueError: an unresolved field, a non-positive horizon, or a camera the scene
            does not have (the message lists the scene's cameras).
    """
    from torchrl.envs import (
        ExcludeTransform,
        GymWrapper,
        RenameTransform,
        StepCounter,
        TransformedEnv,
    )

    try:
        cameras = _checked_cameras(gym_env, cfg)
    except BaseException:
        gym_env.close()
        raise
    base = GymWrapper(gym_env, device=cfg.device)
    base.set_info_dict_reader(SuccessReader())
    env = TransformedEnv(base, RenameTransform(["observation"], [keys.PRIVILEGED_STATE]))
    env.append_transform(StepCounter(max_steps=cfg.max_episode_steps))
    env.append_transform(RobotState(cfg.robot_state_indices))
    rgb = cfg.render_rgb or cfg.point_rgb
    if len(cameras) > 1:
        _append_fused_cloud(env, cameras, cfg, rgb=rgb)
    else:
        env.append_transform(
            MujocoDepthRender(cameras[0], cfg.image_size, rgb=rgb, fast_rgb=cfg.fast_rgb)
        )
        env.append_transform(
            DepthToPointCloud(
                cameras[0],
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
    env.append_transform(LanguageInstruction(task_instruction(cfg.suite, cfg.task)))
    return env
