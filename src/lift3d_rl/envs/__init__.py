"""TorchRL environments that turn MuJoCo depth renders into world-frame point clouds.

One ``make_env(cfg)`` builds any registered suite (:data:`SUITES`: ``metaworld``,
``adroit``) through the shared point-cloud stack (:mod:`lift3d_rl.envs.stack`).

Importing this package has no side effects: MuJoCo's GL back-end is chosen when an env or
a renderer is built (:func:`configure_mujoco_gl`: the user's ``MUJOCO_GL``, else a probed
egl/osmesa, exported to child processes; see :mod:`lift3d_rl.envs.gl`).

Examples:
    >>> from lift3d_rl.envs import make_metaworld_env
    >>> env = make_metaworld_env("button-press", camera="corner", num_points=1024, seed=0)
    >>> td = env.reset(seed=3)
    >>> td["point_cloud"].shape, td["robot_state"].shape
    (torch.Size([1024, 3]), torch.Size([4]))
"""

from __future__ import annotations

from lift3d_rl.envs.adroit import ADROIT_TASKS
from lift3d_rl.envs.benchmark import load_benchmark
from lift3d_rl.envs.builders import make_adroit_env, make_metaworld_env
from lift3d_rl.envs.cameras import CAMERAS, camera_from_mujoco
from lift3d_rl.envs.gl import MujocoGLError, configure_mujoco_gl
from lift3d_rl.envs.info import SuccessReader
from lift3d_rl.envs.metaworld import (
    METAWORLD_TASKS,
    MetaWorldGym,
    make_raw_metaworld,
    metaworld_gym,
    unwrap_metaworld,
)
from lift3d_rl.envs.stack import TaskGym, make_point_cloud_env, task_gym
from lift3d_rl.envs.suite import (
    SUITES,
    EnvSpecs,
    env_specs,
    get_suite,
    make_env,
    make_suite_env,
    resolve_env_config,
)
from lift3d_rl.envs.suite_base import Suite
from lift3d_rl.envs.transforms import (
    CropBox,
    DepthToPointCloud,
    FarthestPointSample,
    MujocoDepthRender,
    NormalizePointCloud,
    RobotState,
    fps_indices,
)

__all__ = [
    "ADROIT_TASKS",
    "CAMERAS",
    "CropBox",
    "DepthToPointCloud",
    "EnvSpecs",
    "FarthestPointSample",
    "METAWORLD_TASKS",
    "MetaWorldGym",
    "MujocoDepthRender",
    "MujocoGLError",
    "NormalizePointCloud",
    "RobotState",
    "SUITES",
    "Suite",
    "SuccessReader",
    "TaskGym",
    "camera_from_mujoco",
    "configure_mujoco_gl",
    "env_specs",
    "fps_indices",
    "get_suite",
    "load_benchmark",
    "make_adroit_env",
    "make_env",
    "make_metaworld_env",
    "make_point_cloud_env",
    "make_raw_metaworld",
    "make_suite_env",
    "metaworld_gym",
    "resolve_env_config",
    "task_gym",
    "unwrap_metaworld",
]
