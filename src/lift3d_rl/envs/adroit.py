"""Adroit hand tasks (gymnasium-robotics) as TorchRL point-cloud environments.

Tasks ``door``, ``hammer``, ``pen`` and ``relocate`` are the gymnasium ids
``AdroitHand<Task>-v1`` (``...Sparse-v1`` with ``sparse_reward=True``) of
gymnasium-robotics 1.4.2. The stack reuses the MetaWorld pipeline's pieces (outermost last)::

    gym.make(id) -> float32 observations        (gymnasium; TimeLimit at max_episode_steps)
    -> GymWrapper + SuccessReader               ("observation", "reward", "success", done keys)
    -> StepCounter(max_episode_steps)           ("step_count", truncation at the horizon)
    -> RobotState(task's hand joints)           ("robot_state", see ADROIT_ROBOT_STATE)
    -> MujocoDepthRender(camera)                ("depth", optional "pixels")
    -> DepthToPointCloud(camera, crop box)      ("point_cloud" per pixel, world frame)
    -> FarthestPointSample(num_points)          ("point_cloud" (N, 3), "num_valid_points")
    -> ExcludeTransform(depth, pixels)          (unless kept)

Cameras are looked up by name in the task's model (``fixed``, ``vil_camera``; pen also has
``view_1`` ... ``view_5``); clouds are back-projected with the camera's real pose into the
world frame. The default crop box of each task (``conf/envs/adroit.yaml``) drops the table
top (z = 0) and the floor (z = -1) and keeps the hand, the object and its goal marker.

Seeding: gymnasium-robotics draws each reset's layout (door position, nail-board height,
pen target orientation, ball and target positions) from the env's ``np_random``, which
``env.reset(seed=s)`` re-seeds, so equal seeds give equal initial states. ``seed`` at
construction seeds the RNG for the following unseeded resets.

``success`` is ``info["success"]`` (``numpy.bool_`` for door, hammer and pen, ``bool`` for
relocate), reported at every step; the episode counts as solved if it is True on any step.

No expert demonstrations: gymnasium-robotics ships no expert policy and there is no
scripted expert (unlike MetaWorld), and the public Adroit datasets (Minari/D4RL, DP3's VRL3
checkpoints) are downloads. Demonstration generation therefore needs an externally
supplied policy (a TensorDict module writing ``"action"``); nothing here claims to
reproduce published Adroit results.
"""

from __future__ import annotations

import functools
from typing import Any

from lift3d_rl import keys
from lift3d_rl.envs.cameras import camera_id
from lift3d_rl.envs.gl import configure_mujoco_gl
from lift3d_rl.envs.metaworld import _gym_env_of

__all__ = [
    "ADROIT_GYM_IDS",
    "ADROIT_ROBOT_STATE",
    "ADROIT_TASKS",
    "adroit_cameras",
    "adroit_crop_box",
    "load_adroit_benchmark",
    "make_adroit_env",
    "make_raw_adroit",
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

ADROIT_ROBOT_STATE: dict[str, tuple[int, ...]] = {
    "door": tuple(range(27)),  # qpos[1:28]: ARRx, ARRy, ARRz, WRJ1..THJ0 (ARTz not observed)
    "hammer": tuple(range(26)),  # qpos[:26]: ARRx, ARRy, WRJ1..THJ0 (obs[26] is the nail)
    "pen": tuple(range(24)),  # qpos[:24]: WRJ1..THJ0 (the pen task has no arm joints)
    "relocate": tuple(range(30)),  # qpos[:30]: ARTx, ARTy, ARTz, ARRx, ARRy, ARRz, WRJ1..THJ0
}
"""Entries of each task's observation that are arm + hand joint positions (radians/metres);
the gymnasium observations put them first, followed by object and goal features."""


def _task_name(task: str) -> str:
    if task not in ADROIT_GYM_IDS:
        raise ValueError(f"unknown Adroit task {task!r}; expected one of {list(ADROIT_TASKS)}")
    return task


@functools.lru_cache(maxsize=1)
def _benchmark() -> dict[str, Any]:
    from lift3d_rl.envs.benchmark import load_benchmark

    return load_benchmark("adroit")


def load_adroit_benchmark() -> dict[str, Any]:
    """``load_benchmark("adroit")``: the keys of :func:`lift3d_rl.envs.load_benchmark` plus
    ``crop_boxes`` (task -> ``{"low": [x, y, z], "high": [x, y, z]}``), as a fresh dict."""
    import copy

    return copy.deepcopy(_benchmark())


def adroit_crop_box(task: str) -> tuple[list[float], list[float]]:
    """The default world-frame crop box ``(low, high)`` of a task, in metres."""
    box = _benchmark()["crop_boxes"][_task_name(task)]
    return [float(v) for v in box["low"]], [float(v) for v in box["high"]]


def make_raw_adroit(task: str, *, max_episode_steps: int = 200, sparse_reward: bool = False) -> Any:
    """The gymnasium Adroit env of ``task`` with float32 observations (no rendering).

    Args:
        task: one of :data:`ADROIT_TASKS`.
        max_episode_steps: gymnasium ``TimeLimit`` horizon.
        sparse_reward: use the ``...Sparse-v1`` id.
    """
    configure_mujoco_gl()
    import gymnasium as gym
    import gymnasium_robotics
    import numpy as np

    gym.register_envs(gymnasium_robotics)
    gym_id = ADROIT_GYM_IDS[_task_name(task)]
    if sparse_reward:
        gym_id = gym_id.replace("-v1", "Sparse-v1")
    env = gym.make(gym_id, max_episode_steps=max_episode_steps, render_mode=None)
    # Not DtypeObservation: casting the float64 Box(-inf, inf) warns about lost precision.
    space = gym.spaces.Box(-np.inf, np.inf, env.observation_space.shape, np.float32)
    return gym.wrappers.TransformObservation(
        env, functools.partial(np.asarray, dtype=np.float32), space
    )


def adroit_cameras(env_or_model: Any) -> list[str]:
    """Camera names of an Adroit ``mujoco.MjModel`` or of an env from :func:`make_adroit_env`."""
    import mujoco

    model = env_or_model if hasattr(env_or_model, "ncam") else unwrap_adroit(env_or_model).model
    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


def make_adroit_env(
    task: str,
    *,
    camera: str = "vil_camera",
    num_points: int = 512,
    image_size: int = 128,
    crop_low: list[float] | None = None,
    crop_high: list[float] | None = None,
    seed: int | None = None,
    max_episode_steps: int = 200,
    robot_state_indices: list[int] | None = None,
    sparse_reward: bool = False,
    render_rgb: bool = False,
    point_rgb: bool = False,
    fast_rgb: bool = True,
    keep_depth: bool = False,
    device: str = "cpu",
) -> Any:
    """An Adroit task as a TorchRL ``TransformedEnv`` emitting world-frame point clouds.

    Args:
        task: one of :data:`ADROIT_TASKS`.
        camera: a camera of the task's model (``vil_camera``, ``fixed``; pen: ``view_1..5``).
        num_points: points per cloud after FPS (fewer survivors are padded by repetition).
        image_size: square depth render size in pixels.
        crop_low: world-frame crop box lower corner; default: the task's box
            (:func:`adroit_crop_box`). Give both corners or neither.
        crop_high: upper corner.
        seed: seeds the env's RNG for the following unseeded resets.
        max_episode_steps: horizon (``truncated`` at this step).
        robot_state_indices: observation entries forming ``robot_state``; default: the
            task's arm + hand joints (:data:`ADROIT_ROBOT_STATE`).
        sparse_reward: use the ``Sparse`` reward variant.
        render_rgb: also emit ``pixels``.
        point_rgb: also emit per-point colour ``point_rgb``.
        fast_rgb: cheap RGB (shadows, reflections, skybox and MSAA off).
        keep_depth: keep the ``depth`` map in the outputs.
        device: TorchRL device of the base env.

    Raises:
        ValueError: unknown task or camera (the message lists the valid names), bad sizes,
            or only one crop corner.
    """
    task = _task_name(task)
    if max_episode_steps <= 0:
        raise ValueError(f"max_episode_steps must be positive; got {max_episode_steps}")
    if (crop_low is None) != (crop_high is None):
        raise ValueError("give both crop_low and crop_high, or neither (task default)")
    if crop_low is None:
        crop_low, crop_high = adroit_crop_box(task)
    gym_env = make_raw_adroit(
        task, max_episode_steps=max_episode_steps, sparse_reward=sparse_reward
    )
    try:
        camera_id(gym_env.unwrapped.model, camera)  # fail now, listing the model's cameras
    except ValueError as err:
        gym_env.close()
        raise ValueError(f"Adroit task {task!r}: {err}") from None

    from torchrl.envs import ExcludeTransform, GymWrapper, StepCounter, TransformedEnv

    from lift3d_rl.envs.info import SuccessReader
    from lift3d_rl.envs.transforms import (
        DepthToPointCloud,
        FarthestPointSample,
        MujocoDepthRender,
        RobotState,
    )

    base = GymWrapper(gym_env, device=device)
    base.set_info_dict_reader(SuccessReader())
    if seed is not None:
        base.set_seed(int(seed))
    indices = ADROIT_ROBOT_STATE[task] if robot_state_indices is None else robot_state_indices
    env = TransformedEnv(base, StepCounter(max_steps=max_episode_steps))
    env.append_transform(RobotState(indices))
    rgb = render_rgb or point_rgb
    env.append_transform(MujocoDepthRender(camera, image_size, rgb=rgb, fast_rgb=fast_rgb))
    env.append_transform(
        DepthToPointCloud(
            camera,
            crop_low=crop_low,
            crop_high=crop_high,
            rgb_key=keys.PIXELS if point_rgb else None,
        )
    )
    env.append_transform(FarthestPointSample(num_points))
    drop = [] if keep_depth else [keys.DEPTH]
    if rgb and not render_rgb:
        drop.append(keys.PIXELS)  # rendered only for point_rgb
    if drop:
        env.append_transform(ExcludeTransform(*drop))
    return env


def unwrap_adroit(env: Any) -> Any:
    """The raw gymnasium-robotics Adroit env (``model``, ``data``, site/body ids) under a
    TorchRL env from :func:`make_adroit_env` (not through SerialEnv/ParallelEnv).

    Raises:
        TypeError: ``env`` is not (a TransformedEnv over) a GymWrapper of an Adroit env.
    """
    gym_env = _gym_env_of(env)
    raw = getattr(gym_env, "unwrapped", None)
    if raw is None or type(raw).__module__.split(".")[-1] not in {
        f"adroit_{t}" for t in ADROIT_TASKS
    }:
        raise TypeError(
            f"expected an env built by lift3d_rl.envs.make_adroit_env; got {type(env).__name__} "
            "(batched envs keep their simulators in the workers)"
        )
    return raw
