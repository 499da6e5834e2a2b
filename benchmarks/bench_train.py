"""Training throughput: samples/s of the BC update for the tiny and ViT-B/32-shaped policies.

    python benchmarks/bench_train.py                 # batch 16, 3 warm-up + 5 timed steps

Synthetic batches (random points in the workspace box, random states/actions), so no
dataset is needed; the ViT-B/32-shaped model is random-init (same compute as pretrained).
Both are measured side by side in one run; the ratio is what transfers across machines.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.config import BCConfig, EncoderConfig, OptimConfig, PolicyConfig
from lift3d_rl.training import BCUpdater, make_loss, make_optimizer
from lift3d_rl.training.trainer import make_policy_default


def synthetic_batch(cfg: BCConfig, batch: int) -> TensorDict:
    low, high = torch.tensor(cfg.env.crop_low), torch.tensor(cfg.env.crop_high)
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
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--steps", type=int, default=5)
    args = ap.parse_args()
    base = BCConfig(optim=OptimConfig(lr=1e-3))
    configs = {
        "tiny (quickstart: 512 pts, 32 tokens, width 128 x 2 blocks, full)": dataclasses.replace(
            base, env=dataclasses.replace(base.env, num_points=512),
            policy=PolicyConfig(encoder=EncoderConfig(backbone="tiny", num_tokens=32, knn=16,
                                                      update="full"))),
        "ViT-B/32-shaped (paper: 1024 pts, 128 tokens, 768 x 12, LoRA)": dataclasses.replace(
            base, policy=PolicyConfig(encoder=EncoderConfig(backbone="clip_vit_b32",
                                                            pretrained=False, update="lora"))),
    }
    print(f"batch {args.batch}, torch threads {torch.get_num_threads()}")
    rates = {}
    for name, cfg in configs.items():
        rate, trainable = measure(cfg, args.batch, args.warmup, args.steps)
        rates[name] = rate
        print(f"{name}: {rate:8.2f} samples/s ({trainable:,} trainable params)")
    names = list(rates)
    print(f"ratio tiny / ViT-B/32 = {rates[names[0]] / rates[names[1]]:.1f}")


if __name__ == "__main__":
    main()
