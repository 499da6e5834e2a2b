"""Cost of checkpoint integrity: save/load with the sha256 digest vs plain ``torch.save``/``load``.

A payload shaped like a real Lift3D checkpoint (the ViT-B/32 policy's state dict, Adam
moments for the LoRA/head parameters only, config, counters, RNG) is written and read
side by side in this run:

* :func:`atomic_torch_save` of the payload (temp file + rename: what a checkpoint cost
  before digests),
* :func:`lift3d_rl.runs.checkpoint.write_checkpoint` (finite check, digest, free-space
  check, atomic save),
* ``torch.load(weights_only=True)`` vs :func:`load_checkpoint` (load + digest + finite check).

Usage::

    python benchmarks/bench_checkpoint.py                 # the ViT-B/32 policy (~88M params)
    python benchmarks/bench_checkpoint.py --backbone tiny --repeats 5
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from lift3d_rl.config import EncoderConfig, EnvConfig, PolicyConfig
from lift3d_rl.models import count_parameters, make_policy
from lift3d_rl.runs.checkpoint import get_rng_state, load_checkpoint
from lift3d_rl.weights import FORMAT_VERSION, atomic_torch_save, write_checkpoint


def _best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backbone", default="clip_vit_b32")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)

    policy = make_policy(PolicyConfig(encoder=EncoderConfig(backbone=args.backbone)),
                         EnvConfig(num_points=1024), action_dim=4, state_dim=4)  # MetaWorld
    trainable = [p for p in policy.parameters() if p.requires_grad]
    opt = torch.optim.Adam(trainable)
    for p in trainable:
        p.grad = torch.zeros_like(p)
    opt.step()
    payload = {"format_version": FORMAT_VERSION, "model": policy.state_dict(),
               "optimizer": opt.state_dict(), "scheduler": None, "config": {"seed": 0},
               "counters": {"step": 1}, "rng": get_rng_state()}
    _, total = count_parameters(policy)
    with tempfile.TemporaryDirectory() as d:
        plain, ours = Path(d) / "plain.pt", Path(d) / "ours.pt"
        t_save = _best(lambda: atomic_torch_save(payload, plain), args.repeats)
        t_ours = _best(lambda: write_checkpoint(payload, ours), args.repeats)
        t_load = _best(lambda: torch.load(plain, map_location="cpu", weights_only=True),
                       args.repeats)
        t_verify = _best(lambda: load_checkpoint(ours), args.repeats)
        size = ours.stat().st_size / 2**20
    print(f"backbone {args.backbone}: {total / 1e6:.1f}M parameters, checkpoint {size:.0f} MB, "
          f"best of {args.repeats}, 1 thread")
    print(f"save  atomic_torch_save {t_save:.3f} s | write_checkpoint {t_ours:.3f} s | "
          f"ratio {t_ours / t_save:.2f}x")
    print(f"load  torch.load {t_load:.3f} s | load_checkpoint {t_verify:.3f} s | "
          f"ratio {t_verify / t_load:.2f}x")


if __name__ == "__main__":
    main()
