"""Demonstration throughput: env steps/s of scripted-expert collection, depth-only path.

Collects a few full episodes through the same code path as ``collect_demos`` (TorchRL
env + depth -> world-frame cloud transforms + scripted expert + success filter), and,
side by side in the same run, the bare MetaWorld physics + expert loop without any
rendering, then extrapolates one task's 25 x 200-step training split.

    python benchmarks/bench_collect.py --task button-press --camera corner --episodes 3
"""

from __future__ import annotations

import argparse
import time

from lift3d_rl.envs.gl import configure_mujoco_gl

configure_mujoco_gl()

import numpy as np  # noqa: E402
import torch  # noqa: E402

from lift3d_rl.config import EnvConfig  # noqa: E402
from lift3d_rl.data import collect_split, make_expert  # noqa: E402


def bench_env_stack(
    env_cfg: EnvConfig, episodes: int, num_threads: int | None
) -> tuple[float, int, float]:
    """Seconds, steps collected and env build time through ``make_env`` + ``collect_split``.

    ``num_threads``: torch intra-op threads during collection (None: torch's default).
    """
    from lift3d_rl.envs import make_env

    t0 = time.perf_counter()
    env = make_env(env_cfg)
    build = time.perf_counter() - t0
    expert = make_expert(env_cfg.task)
    collect_split(
        env,
        expert,
        num_episodes=1,
        seed_start=999,
        max_steps=5,
        min_success_steps=0,
        max_retries=0,
        progress=False,
    )  # warm-up (renderer)
    t0 = time.perf_counter()
    res = collect_split(
        env,
        expert,
        num_episodes=episodes,
        seed_start=0,
        max_steps=env_cfg.max_episode_steps,
        min_success_steps=0,
        max_retries=0,
        progress=False,
        num_threads=num_threads,
    )
    seconds = time.perf_counter() - t0
    env.close()
    return seconds, int(res.data.shape[0]), build


def bench_bare(task: str, episodes: int, steps: int) -> tuple[float, int]:
    """Seconds and steps of raw MetaWorld physics + expert, no rendering, no TorchRL."""
    import gymnasium as gym
    import metaworld  # noqa: F401  (registers the envs)

    from lift3d_rl.data import ScriptedExpert

    env = gym.make("Meta-World/MT1", env_name=f"{task}-v3")
    expert = ScriptedExpert(task)
    n = 0
    t0 = time.perf_counter()
    for ep in range(episodes):
        obs, _ = env.reset(seed=ep)
        for _ in range(steps):
            action = expert(torch.from_numpy(obs.astype(np.float32))).numpy()
            obs, *_ = env.step(action)
            n += 1
    seconds = time.perf_counter() - t0
    env.close()
    return seconds, n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="button-press")
    parser.add_argument("--camera", default="corner")
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument("--num-points", type=int, default=1024)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args()

    env_cfg = EnvConfig(
        task=args.task,
        camera=args.camera,
        image_size=args.image_size,
        num_points=args.num_points,
        max_episode_steps=args.steps,
    )
    default_threads = torch.get_num_threads()
    one_s, one_n, build_s = bench_env_stack(env_cfg, args.episodes, num_threads=1)
    dflt_s, dflt_n, _ = bench_env_stack(env_cfg, args.episodes, num_threads=None)
    bare_s, bare_n = bench_bare(args.task, args.episodes, args.steps)
    one_sps, dflt_sps, bare_sps = one_n / one_s, dflt_n / dflt_s, bare_n / bare_s
    split_s = 25 * 200 / one_sps
    print(
        f"task={args.task} camera={args.camera} {args.image_size}px {args.num_points} points, "
        f"{args.episodes} episodes x {args.steps} steps"
    )
    print(f"env build (make_env):                         {build_s:6.2f} s")
    rows = [
        ("collection, 1 torch thread (library default)", one_sps),
        (f"collection, {default_threads} torch threads", dflt_sps),
        ("bare MetaWorld + expert, no render, no TorchRL", bare_sps),
    ]
    for label, sps in rows:
        print(f"{label:<47} {sps:7.1f} env steps/s ({1000 / sps:5.1f} ms/step)")
    print(f"ratio 1 thread / {default_threads} threads:  {one_sps / dflt_sps:5.2f}x")
    print(f"ratio bare / 1-thread stack: {bare_sps / one_sps:5.1f}x")
    print(
        f"extrapolated 25 x 200-step train split (1 thread): {split_s:6.1f} s "
        f"(target < 120 s: {'met' if split_s < 120 else 'NOT met'})"
    )


if __name__ == "__main__":
    main()
