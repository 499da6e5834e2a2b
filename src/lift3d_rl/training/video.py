"""Evaluation videos: replay a few seeded evaluation episodes with RGB rendering -> mp4.

RGB renders are expensive on CPU (software GL), so videos are recorded in a separate
pass over the first ``eval.videos`` evaluation seeds, only at the final evaluation.
The policy sees the same point clouds as during evaluation (the ``pixels`` key is
produced alongside and never read by the policy).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import ExplorationType, set_exploration_type

from lift3d_rl import keys
from lift3d_rl.atomic import atomic_path
from lift3d_rl.config import EnvConfig
from lift3d_rl.threads import torch_threads
from lift3d_rl.training.evaluate import EnvFactory, default_env_factory, with_policy_transforms


def write_mp4(frames: np.ndarray, path: str | os.PathLike, fps: int = 20) -> Path:
    """Write ``frames`` ``(T, H, W, 3)`` uint8 to an H.264 mp4 (temp file + rename)."""
    import imageio.v2 as imageio

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be (T, H, W, 3) uint8; got {frames.shape} {frames.dtype}")
    with atomic_path(path) as tmp, imageio.get_writer(
        tmp, fps=fps, format="FFMPEG", macro_block_size=1
    ) as writer:
        for frame in frames:
            writer.append_data(frame)
    return Path(path)


def record_videos(policy: TensorDictModuleBase, env_cfg: EnvConfig, seeds: Sequence[int],
                  out_dir: str | os.PathLike, *, stop_on_success: bool = True,
                  env_factory: EnvFactory | None = None, fps: int = 20) -> list[Path]:
    """Roll out ``policy`` once per seed with ``pixels`` rendered and save ``seed_<s>.mp4``.

    Returns:
        The written video paths, one per seed.
    """
    if not seeds:
        return []
    from lift3d_rl.envs.suite import resolve_env_config

    factory = env_factory or default_env_factory()
    cfg = dataclasses.replace(resolve_env_config(env_cfg), render_rgb=True,
                              terminate_on_success=stop_on_success)
    env = with_policy_transforms(factory(cfg, episode_seeds=list(seeds)), policy)
    was_training = policy.training
    policy.eval()
    paths = []
    try:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC), \
                torch_threads(1):
            for seed in seeds:
                td = env.rollout(cfg.max_episode_steps, policy, break_when_any_done=True,
                                 auto_cast_to_device=True)  # policy may sit on a GPU
                frames = torch.cat([td.get(keys.PIXELS), td.get(("next", keys.PIXELS))[-1:]])
                paths.append(write_mp4(frames.numpy(), Path(out_dir) / f"seed_{seed}.mp4", fps))
    finally:
        env.close()
        policy.train(was_training)
    return paths
