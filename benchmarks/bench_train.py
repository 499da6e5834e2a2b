"""Training throughput: samples/s of the BC update for the tiny and ViT-B/32-shaped policies.

    python benchmarks/bench_train.py                 # batch 16, 1 warm-up + 3 timed steps

Synthetic batches (random points in the workspace box, random states/actions), so no
dataset is needed; the ViT-B/32-shaped model is random-init (same compute as pretrained).
Both are measured side by side in one run; the ratio is what transfers across machines.
"""

from __future__ import annotations

import argparse
import time

import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.config import BCConfig
from lift3d_rl.runs.policy import make_policy_default
from lift3d_rl.training import BCUpdater, make_loss, make_optimizer
from lift3d_rl.training.run import as_bc_config


def preset(name: str) -> BCConfig:
    """A preset of ``recipes/conf`` as a :class:`BCConfig`."""
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from lift3d_rl.config import register_configs

    register_configs()
    conf = Path(__file__).resolve().parents[1] / "recipes" / "conf"
    with initialize_config_dir(str(conf), version_base="1.3"):
        return as_bc_config(compose(name))


def synthetic_batch(cfg: BCConfig, batch: int) -> TensorDict:
    low, high = torch.tensor(cfg.env.crop_low), torch.tensor(cfg.env.crop_high)  # resolved
    pts = low + (high - low) * torch.rand(batch, cfg.env.num_points, 3)
    return TensorDict({keys.POINT_CLOUD: pts, keys.ROBOT_STATE: torch.rand(batch, 4),
                       keys.ACTION: torch.rand(batch, 4) * 2 - 1}, batch_size=[batch])


def measure(cfg: BCConfig, batch: int, warmup: int, steps: int) -> tuple[float, int]:
    torch.manual_seed(0)
    policy = make_policy_default(cfg)
    update = BCUpdater(make_loss(policy), make_optimizer(cfg.optim, policy.parameters()))
    data = synthetic_batch(cfg, batch)
    for i in range(warmup):
        update(data, step=i)
    t0 = time.perf_counter()
    for i in range(steps):
        update(data, step=i)
    trainable = sum(p.numel() for p in policy.parameters() if p.requires_grad)
    return steps * batch / (time.perf_counter() - t0), trainable


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--threads", default="1,2", help="intra-op thread counts to compare")
    args = ap.parse_args()
    paper = preset("paper")
    paper.policy.encoder.pretrained = False  # same compute; no weights needed
    configs = {
        "tiny (quickstart preset)": preset("quickstart"),
        "ViT-B/32-shaped (paper preset, random init)": paper,
    }
    print(f"batch {args.batch}, {args.warmup} warm-up + {args.steps} timed steps")
    rates = {}
    for threads in (int(t) for t in args.threads.split(",")):
        torch.set_num_threads(threads)
        for name, cfg in configs.items():
            rate, trainable = measure(cfg, args.batch, args.warmup, args.steps)
            rates[name, threads] = rate
            print(f"{threads} thread(s)  {name:45s} {rate:8.2f} samples/s "
                  f"({trainable:,} trainable params)")
        names = list(configs)
        print(f"{threads} thread(s)  ratio tiny / ViT-B/32 = "
              f"{rates[names[0], threads] / rates[names[1], threads]:.1f}")


if __name__ == "__main__":
    main()
