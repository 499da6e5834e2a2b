"""Forward+backward throughput of the Lift3D policy and the tokenizer's share of a step.

For each configuration, one training step (batch ``--batch``, ``--points`` points) is split
into its parts, all measured side by side in this run:

* tokenizer forward (normalisation, FPS, kNN, shared Linear + max-pool) and backward,
* FPS + kNN alone (no grad; part of the tokenizer forward),
* lifted ViT + head forward and backward.

Also compares :func:`neighbour_max` with the direct ``gather(...).amax`` form (forward +
backward) on the first stage's shapes.

Usage::

    python benchmarks/bench_model.py                      # tiny and ViT-B/32, 3 steps each
    python benchmarks/bench_model.py --configs tiny --steps 10
"""

from __future__ import annotations

import argparse
import resource
import time

import torch

from lift3d_rl.config import EncoderConfig, EnvConfig, PolicyConfig
from lift3d_rl.envs import resolve_env_config
from lift3d_rl.geometry import farthest_point_sample, gather, knn
from lift3d_rl.models import count_parameters, make_policy
from lift3d_rl.models.tokenizer import FPS_BACKEND, KNN_BACKEND, neighbour_max

CONFIGS = {"tiny": "tiny", "vit_b32": "clip_vit_b32"}


def _fps_knn(tokenizer, xyz: torch.Tensor) -> None:
    with torch.no_grad():
        for stage, m in zip(tokenizer.stages, tokenizer.centre_schedule(xyz.shape[1]), strict=True):
            centres = gather(xyz, farthest_point_sample(xyz, m, backend=FPS_BACKEND))
            knn(centres, xyz, min(stage.knn, xyz.shape[1]), backend=KNN_BACKEND)
            xyz = centres


def bench_config(
    name: str, batch: int, points: int, steps: int, **encoder: int
) -> dict[str, float]:
    """Median seconds of each part of a training step for one configuration."""
    torch.manual_seed(0)
    env_cfg = resolve_env_config(EnvConfig(num_points=points))  # the suite's box
    enc_cfg = EncoderConfig(backbone=CONFIGS[name], **encoder)
    policy = make_policy(PolicyConfig(encoder=enc_cfg), env_cfg, action_dim=4, state_dim=4)
    enc, head = policy.encoder, policy.head
    low, high = torch.tensor(env_cfg.crop_low), torch.tensor(env_cfg.crop_high)
    pts = low + (high - low) * torch.rand(batch, points, 3)
    state = torch.rand(batch, 4)
    target = torch.rand(batch, 4)
    rows: dict[str, list[float]] = {k: [] for k in ("tok_fwd", "tok_bwd", "vit", "fps_knn")}
    for step in range(steps + 1):  # step 0 warms up
        policy.zero_grad(set_to_none=True)
        t0 = time.perf_counter()
        tokens, centres = enc.tokenize(pts)
        t1 = time.perf_counter()
        leaf = tokens.detach().requires_grad_(True)
        action = head(enc.lifted_vit(leaf, centres), state)
        torch.nn.functional.mse_loss(action, target).backward()
        t2 = time.perf_counter()
        tokens.backward(leaf.grad)
        t3 = time.perf_counter()
        _fps_knn(enc.tokenize.tokenizer, enc.tokenize.normalise(pts))
        t4 = time.perf_counter()
        if step:
            for key, value in zip(rows, (t1 - t0, t3 - t2, t2 - t1, t4 - t3), strict=True):
                rows[key].append(value)
    med = {k: float(torch.tensor(v).median()) for k, v in rows.items()}
    med["step"] = med["tok_fwd"] + med["tok_bwd"] + med["vit"]
    trainable, total = count_parameters(policy)
    med["trainable"], med["total"] = float(trainable), float(total)
    return med


def bench_neighbour_max(batch: int, repeats: int = 3) -> tuple[float, float]:
    """(neighbour_max, gather+amax) seconds for forward+backward on ViT-B stage-1 shapes."""
    feats = torch.randn(batch, 1024, 192, requires_grad=True)
    idx = torch.randint(0, 1024, (batch, 512, 64))
    times = []
    for fn in (neighbour_max, lambda f, i: gather(f, i).amax(dim=2)):
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn(feats, idx).sum().backward()
            best = min(best, time.perf_counter() - t0)
        times.append(best)
    return times[0], times[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--points", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--tokens", type=int, default=128, help="policy.encoder.num_tokens")
    parser.add_argument("--knn", type=int, default=64, help="policy.encoder.knn")
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)  # 1 is steadier when other jobs share the cores
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch {args.batch}, "
          f"{args.points} points, {args.tokens} tokens, k={args.knn}, median of {args.steps} steps")
    for name in args.configs:
        r = bench_config(
            name, args.batch, args.points, args.steps, num_tokens=args.tokens, knn=args.knn
        )
        tok = r["tok_fwd"] + r["tok_bwd"]
        print(
            f"{name:8s} params {r['trainable'] / 1e6:.3f}M/{r['total'] / 1e6:.2f}M | "
            f"step {r['step']:.3f}s = {args.batch / r['step']:.1f} samples/s | "
            f"tokenizer {tok:.3f}s ({100 * tok / r['step']:.1f}%; fwd {r['tok_fwd']:.3f}, "
            f"bwd {r['tok_bwd']:.3f}; FPS+kNN {r['fps_knn']:.3f}s = "
            f"{100 * r['fps_knn'] / r['step']:.1f}%) | ViT+head {r['vit']:.3f}s "
            f"({100 * r['vit'] / r['step']:.1f}%)"
        )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB -> GiB (Linux)
    print(f"peak resident memory of this process: {peak:.2f} GiB")
    fast, direct = bench_neighbour_max(args.batch)
    print(f"neighbour max-pool, stage-1 ViT-B shapes, fwd+bwd: {fast:.3f}s vs direct "
          f"gather+amax {direct:.3f}s (ratio {direct / fast:.2f})")


if __name__ == "__main__":
    main()
