"""Evaluation throughput: env steps/s for N rollouts of the tiny policy, three ways.

    python benchmarks/bench_eval.py                  # 25 rollouts x 50 steps, 2 workers
    python benchmarks/bench_eval.py --steps 200 --workers 2

Compares, in one run on this machine: a plain Python loop over one env (one seeded
``env.rollout`` per episode), a TorchRL ``Collector`` over ``SerialEnv(workers)`` and over
``ParallelEnv(workers)``. Episodes run their full length (no stop at success) so every
variant does the same work; env construction time is reported separately.
"""

from __future__ import annotations

import argparse
import time

from lift3d_rl.envs.gl import configure_mujoco_gl

configure_mujoco_gl()

import torch  # noqa: E402
from bench_train import preset  # noqa: E402

from lift3d_rl.config import EvalConfig  # noqa: E402
from lift3d_rl.training import evaluate  # noqa: E402
from lift3d_rl.training import metrics as M  # noqa: E402
from lift3d_rl.training.run import make_policy_default  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=25)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    cfg = preset("quickstart")
    cfg.env.max_episode_steps = args.steps
    torch.manual_seed(0)
    policy = make_policy_default(cfg)
    warm = EvalConfig(mode="loop", episodes=1, stop_on_success=False)
    evaluate(policy, cfg.env, warm)  # one-time costs (kernel builds, first renders)
    variants = {
        "plain loop (1 env)": EvalConfig(mode="loop", num_envs=1),
        f"Collector + SerialEnv({args.workers})": EvalConfig(num_envs=args.workers),
        f"Collector + ParallelEnv({args.workers})": EvalConfig(num_envs=args.workers,
                                                               parallel=True),
    }
    print(f"{args.episodes} rollouts x {args.steps} steps, task {cfg.env.task}, "
          f"{cfg.env.image_size}px, {cfg.env.num_points} points, torch threads "
          f"{torch.get_num_threads()}")
    results = {}
    for name, ecfg in variants.items():
        ecfg.episodes, ecfg.stop_on_success = args.episodes, False
        t0 = time.perf_counter()
        out = evaluate(policy, cfg.env, ecfg)
        total = time.perf_counter() - t0
        steps = out[M.EVAL_EPISODE_LENGTH] * out[M.EVAL_NUM_EPISODES]
        results[name] = out[M.EVAL_ENV_STEPS_PER_S]
        print(f"{name:32s} {out[M.EVAL_ENV_STEPS_PER_S]:7.1f} env steps/s in rollouts, "
              f"{steps / total:7.1f} incl. env start-up ({total:5.1f} s)")
    base = results["plain loop (1 env)"]
    for name, v in results.items():
        print(f"ratio {name:32s} / plain loop = {v / base:5.2f} (rollout steps/s)")


if __name__ == "__main__":
    main()
