"""``--env.type=lift3d_metaworld``: our TorchRL MetaWorld point-cloud stack as a LeRobot env.

Registered with ``EnvConfig.register_subclass`` (the package's ``__init__`` imports this
light module; the simulator and lift3d_rl's env code are imported when the envs are made,
:mod:`lerobot_policy_lift3d.env_gym`). Each sub-env is ``lift3d_rl.envs.make_env`` of the
same :class:`lift3d_rl.config.EnvConfig` our evaluation builds (world-frame fused cloud,
crop box, FPS, robot state), so ``lerobot-eval --policy.path=<converted run> --env.type=
lift3d_metaworld`` plays what ``recipes/eval_metaworld.py`` plays:

* observations ``pointcloud`` ``(num_points, 3)`` and ``agent_pos`` (the robot state),
  which LeRobot's ``preprocess_observation`` passes on as ``observation.pointcloud`` and
  ``observation.state``;
* ``info["is_success"]`` every step (MetaWorld's ``success``); with
  ``terminate_on_success`` (our ``eval.stop_on_success``, on by default as there) the
  episode ends at the first success;
* the horizon ``max_episode_steps`` (None: the suite's default for the task), exposed as
  ``_max_episode_steps``, which ``lerobot-eval`` reads;
* ``reset(seed=s)`` plays our layout of seed ``s``: ``lerobot-eval --seed=S`` gives episode
  ``i`` the seed ``S + i``, so ``--seed`` = our ``eval.seed_start`` (100000 by default)
  plays the same layouts as our evaluation, episode for episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

__all__ = ["CLOUD_OBS", "STATE_OBS", "Lift3DMetaWorldEnv"]

CLOUD_OBS = "pointcloud"  # -> observation.pointcloud (preprocess_observation's pass-through)
STATE_OBS = "agent_pos"  # -> observation.state
METAWORLD_ACTION_DIM = 4  # end-effector displacement (3) + gripper (1)


@EnvConfig.register_subclass("lift3d_metaworld")
@dataclass
class Lift3DMetaWorldEnv(EnvConfig):
    """Our MetaWorld point-cloud env; the fields are :class:`lift3d_rl.config.EnvConfig`'s
    (None: the suite's default for the task, as our recipes resolve them)."""

    task: str | None = "button-press"
    fps: int = 80  # MetaWorld's control rate (videos only)
    camera: str | None = None
    image_size: int = 224
    num_points: int = 1024
    max_episode_steps: int | None = None
    crop_low: list[float] | None = None
    crop_high: list[float] | None = None
    robot_state_indices: list[int] | None = None
    terminate_on_success: bool = True  # our eval.stop_on_success (default true)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=lambda: {
        "action": "action", STATE_OBS: "observation.state",
        CLOUD_OBS: "observation.pointcloud"})

    def __post_init__(self) -> None:
        n_state = (len(self.robot_state_indices) if self.robot_state_indices is not None
                   else METAWORLD_ACTION_DIM)  # MetaWorld's default: hand xyz + gripper
        self.features = {
            "action": PolicyFeature(FeatureType.ACTION, (METAWORLD_ACTION_DIM,)),
            STATE_OBS: PolicyFeature(FeatureType.STATE, (n_state,)),
            CLOUD_OBS: PolicyFeature(FeatureType.ENV, (self.num_points, 3)),
            **self.features}

    def lift3d_env_fields(self) -> dict[str, Any]:
        """The :class:`lift3d_rl.config.EnvConfig` fields of this env."""
        return {"suite": "metaworld", "task": self.task, "camera": self.camera,
                "image_size": self.image_size, "num_points": self.num_points,
                "max_episode_steps": self.max_episode_steps, "crop_low": self.crop_low,
                "crop_high": self.crop_high, "robot_state_indices": self.robot_state_indices,
                "terminate_on_success": self.terminate_on_success}

    @property
    def gym_kwargs(self) -> dict[str, Any]:
        return self.lift3d_env_fields()

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, Any]:
        from lerobot_policy_lift3d.env_gym import make_vector_env

        return {self.type: {0: make_vector_env(self.gym_kwargs, n_envs, use_async_envs)}}
