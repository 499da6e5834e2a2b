"""Evaluation videos: replay a few seeded evaluation episodes with RGB rendering -> mp4.

RGB renders are expensive on CPU (software GL), so videos are recorded in a separate
pass over the first ``eval.videos`` evaluation seeds, only at the final evaluation.
The policy sees the same point clouds as during evaluation (the ``pixels`` key is
produced alongside and never read by the policy).

Inside a run's :class:`~lift3d_rl.training.eval_workers.EvalWorkers` block, the pass
reuses the kept evaluation env when it is one worker in this process (``eval.num_envs:
1``, no ``eval.perturb``): the env is cued to the video seeds, a second renderer on the
same simulator and camera films the RGB frame of every observation the policy acts on
(the depth renders, and so the clouds and actions, are the env's own), and the env is
rewound afterwards. Batched envs (``num_envs > 1``) get a video env of their own, as
outside the block: their simulators live in the workers (in other processes for
``ParallelEnv``), and a started batched env cannot grow a ``pixels`` entry (its buffers
are laid out from the specs at start-up). Each frame shows the camera image
(or, without one, the depth map) next to the policy's point cloud, projected by
:func:`lift3d_rl.viz.render_point_cloud` from a fixed three-quarter view, coloured by
height (:func:`episode_frames`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Compose, EnvBase, ExplorationType, TransformedEnv, set_exploration_type

from lift3d_rl import keys
from lift3d_rl.config import EnvConfig
from lift3d_rl.envs.suite import resolve_env_config
from lift3d_rl.envs.task_list import task_configs
from lift3d_rl.envs.transforms import MujocoDepthRender
from lift3d_rl.runs.policy import EnvFactory
from lift3d_rl.threads import torch_threads
from lift3d_rl.training import eval_workers
from lift3d_rl.training.eval_workers import EvalWorkerEnv
from lift3d_rl.training.evaluate import default_env_factory, with_policy_transforms
from lift3d_rl.viz import (
    cloud_bounds,
    depth_image,
    render_point_cloud,
    side_by_side,
    write_mp4,
)


def episode_frames(td: TensorDictBase, *, bounds=None, view: str = "oblique") -> np.ndarray:
    """``(T + 1, H, W', 3)`` uint8 frames of a rollout: camera image | point cloud.

    The camera image is ``pixels`` (else the ``depth`` map in grey, else nothing); the
    cloud picture is as tall as the image (224 px without one), its view box ``bounds``
    (default: the box around the episode's clouds) fixed for the whole episode.

    Args:
        td: an ``env.rollout`` TensorDict of shape ``(T,)`` holding ``point_cloud`` (and
            ``pixels`` or ``depth``) at the root and under ``"next"``.
        bounds (tuple | None): ``(low, high)`` of the view box (e.g. the env's crop box).
        view: see :data:`lift3d_rl.viz.VIEWS`.
    """
    def both(key):
        if key not in td.keys() or ("next", key) not in td.keys(True):
            return None
        return torch.cat([td.get(key), td.get(("next", key))[-1:]]).cpu().numpy()

    clouds = both(keys.POINT_CLOUD)
    camera = both(keys.PIXELS)
    if camera is None:
        depth = both(keys.DEPTH)
        camera = None if depth is None else np.stack([depth_image(d) for d in depth])
    if clouds is None:
        if camera is None:
            raise ValueError("the rollout has neither point_cloud nor pixels/depth to show")
        return camera
    bounds = cloud_bounds(clouds) if bounds is None else bounds
    size = camera.shape[1] if camera is not None else 224
    frames = []
    for t, cloud in enumerate(clouds):
        pic = render_point_cloud(cloud, size, bounds=bounds, view=view)
        frames.append(pic if camera is None else side_by_side(camera[t], pic))
    return np.stack(frames)


def record_videos(policy: TensorDictModuleBase, env_cfg: EnvConfig, seeds: Sequence[int],
                  out_dir: str | os.PathLike, *, stop_on_success: bool = True,
                  env_factory: EnvFactory | None = None, fps: int = 20) -> list[Path]:
    """Roll out ``policy`` once per seed with ``pixels`` rendered and save ``seed_<s>.mp4``.

    For a task list (``env_cfg.task``), the same per task into ``out_dir/<task>/``.

    Returns:
        The written video paths, one per seed (and task).
    """
    if not seeds:
        return []
    if len(env_cfg.tasks) > 1:
        return record_task_videos(policy, env_cfg, seeds, out_dir, stop_on_success=stop_on_success,
                                  env_factory=env_factory, fps=fps)
    factory = env_factory or default_env_factory()
    cfg = dataclasses.replace(resolve_env_config(env_cfg), render_rgb=True,
                              terminate_on_success=stop_on_success)
    pool = eval_workers.active()
    kept = (pool.in_process_env(dataclasses.replace(cfg, render_rgb=env_cfg.render_rgb),
                                env_factory, policy) if pool is not None else None)
    if kept is not None:
        paths = _record_on_kept_env(kept, policy, cfg, seeds, out_dir, fps)
        if paths is not None:
            return paths
    env = with_policy_transforms(factory(cfg, episode_seeds=list(seeds)), policy)
    paths = []
    try:
        with _acting(policy):
            for seed in seeds:
                td = env.rollout(cfg.max_episode_steps, policy, break_when_any_done=True,
                                 auto_cast_to_device=True)  # policy may sit on a GPU
                paths.append(write_mp4(episode_frames(td),
                                       Path(out_dir) / f"seed_{seed}.mp4", fps))
    finally:
        env.close()
    return paths


@contextlib.contextmanager
def _acting(policy: TensorDictModuleBase) -> Iterator[None]:
    """``policy`` filmed as evaluation acts: eval mode, no grad, deterministic, one thread;
    its training mode is restored afterwards."""
    was_training = policy.training
    policy.eval()
    try:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC), \
                torch_threads(1):
            yield
    finally:
        policy.train(was_training)


class _Filming(TensorDictModuleBase):
    """``policy``, filming one frame (``film()``) of every observation before acting."""

    def __init__(self, policy: TensorDictModuleBase, film: Callable[[], None]) -> None:
        super().__init__()
        self.policy = policy
        self.film = film
        self.in_keys, self.out_keys = list(policy.in_keys), list(policy.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.film()
        return self.policy(tensordict)


def _parts_of(env: EnvBase) -> tuple[EvalWorkerEnv | None, MujocoDepthRender | None]:
    """The worker env and the (first camera's) depth renderer inside a kept eval env."""
    worker, render, obj = None, None, env
    while isinstance(obj, TransformedEnv):
        if isinstance(obj, EvalWorkerEnv) and worker is None:
            worker = obj
        transforms = obj.transform if isinstance(obj.transform, Compose) else [obj.transform]
        render = render or next((t for t in transforms if isinstance(t, MujocoDepthRender)),
                                None)
        obj = obj.base_env
    return worker, render


def _record_on_kept_env(env: EnvBase, policy: TensorDictModuleBase, cfg: EnvConfig,
                        seeds: Sequence[int], out_dir: str | os.PathLike,
                        fps: int) -> list[Path] | None:
    """:func:`record_videos` on a kept one-worker eval env (see the module docstring);
    ``None`` when the env is not a MuJoCo point-cloud env that can be cued to seeds."""
    worker, depth = _parts_of(env)
    if worker is None or depth is None or not worker.cue_episodes(seeds):
        return None
    camera: MujocoDepthRender | None = None
    frames: list[torch.Tensor] = []

    def film() -> None:
        nonlocal camera
        if camera is None:  # on the simulator the depth renderer draws (known after a reset)
            if depth._sim is None:
                raise RuntimeError("the kept evaluation env has not rendered yet")
            model, data = depth._sim
            samples = model.vis.quality.offsamples  # fast_rgb zeroes it for its own context
            camera = MujocoDepthRender.for_simulator(
                model, data, depth.camera, depth.height, depth.width, rgb=True,
                fast_rgb=cfg.fast_rgb)
            camera._ensure_renderer()
            model.vis.quality.offsamples = samples
        frames.append(torch.from_numpy(camera.render()[1]))

    paths = []
    try:
        with _acting(policy):
            for seed in seeds:
                frames.clear()
                td = env.rollout(cfg.max_episode_steps, _Filming(policy, film),
                                 break_when_any_done=True, auto_cast_to_device=True)
                film()  # the last observation
                shown = torch.stack(frames)
                td.set(keys.PIXELS, shown[:-1])
                td.set(("next", keys.PIXELS), shown[1:])
                paths.append(write_mp4(episode_frames(td),
                                       Path(out_dir) / f"seed_{seed}.mp4", fps))
    finally:
        if camera is not None:
            camera.close()
        worker.rewind_episodes()  # the next evaluation plays its own seeds again
    return paths


def record_task_videos(policy: TensorDictModuleBase, env_cfg: EnvConfig, seeds: Sequence[int],
                       out_dir: str | os.PathLike, **kwargs: Any) -> list[Path]:
    """:func:`record_videos` per task, into ``out_dir/<task>/``."""
    return [p for c in task_configs(env_cfg)
            for p in record_videos(policy, c, seeds, Path(out_dir) / c.task, **kwargs)]
