"""Training throughput with and without the token cache, and the tokenizer's share of a step.

    python benchmarks/bench_token_cache.py                    # quickstart + paper policy
    python benchmarks/bench_token_cache.py --configs quickstart --steps 5 --repeats 3
    python benchmarks/bench_token_cache.py --compile --batch 4  # + cached and compiled

For each policy (the ``quickstart`` preset's and the ``paper`` preset's ViT-B/32 + LoRA,
random-init weights: same compute as pretrained), the real BC update (``BCUpdater``:
BCLoss forward, backward, Adam) runs on one fixed synthetic batch of ``--batch`` clouds,
live (FPS + kNN searched at every step, ``data.token_cache=off``) and cached (the batch
carries :data:`~lift3d_rl.keys.TOKEN_INDEX`, as training batches do by default). The two
variants alternate within each repeat (the machine is shared), and the medians are
compared. The tokenizer's share of a step is measured separately on the same batch: its
forward (normalisation, FPS + kNN when live, Linear + max-pool) and backward, over the
whole step's time. ``--compile`` adds a third variant, cached and compiled
(``compile=true``, inductor's default mode: on a CPU, C++/OpenMP kernels; CUDA graphs
need a GPU), whose compilation time (the first step) is printed apart.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch
from bench_train import preset

from lift3d_rl import keys
from lift3d_rl.models import make_policy
from lift3d_rl.models.token_cache import attach_token_index, token_index
from lift3d_rl.training import BCUpdater, make_loss, make_optimizer
from lift3d_rl.training.device import compile_policy


def synthetic_batch(cfg, batch: int):
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(0)
    low, high = torch.tensor(cfg.env.crop_low), torch.tensor(cfg.env.crop_high)
    pts = low + (high - low) * torch.rand(batch, cfg.env.num_points, 3, generator=g)
    return TensorDict({keys.POINT_CLOUD: pts, keys.ROBOT_STATE: torch.rand(batch, 4, generator=g),
                       keys.ACTION: torch.rand(batch, 4, generator=g) * 2 - 1},
                      batch_size=[batch])


class Variant:
    """One policy + optimiser; ``step()`` times one update, ``split()`` the tokenizer part."""

    def __init__(self, cfg, batch: int, cached: bool, compiled: bool = False) -> None:
        torch.manual_seed(0)
        self.policy = make_policy(cfg.policy, cfg.env, action_dim=4, state_dim=4).train()
        if compiled:
            compile_policy(self.policy, "default")  # what compile=true does to a run's policy
        self.update = BCUpdater(make_loss(self.policy),
                                make_optimizer(cfg.optim, self.policy.parameters()))
        self.data = synthetic_batch(cfg, batch)
        if cached:
            attach_token_index(self.data, self.policy)
        self.tokenize = self.policy.encoder.tokenize
        self.index = self.data.get(keys.TOKEN_INDEX, None)
        self.n = 0

    def step(self) -> float:
        t0 = time.perf_counter()
        self.update(self.data, self.n)
        self.n += 1
        return time.perf_counter() - t0

    def tokenizer_seconds(self) -> float:
        """Forward + backward of the tokenizer alone on the batch."""
        t0 = time.perf_counter()
        tokens, centres = self.tokenize(self.data[keys.POINT_CLOUD], self.index)
        (tokens.sum() + centres.sum()).backward()
        self.policy.zero_grad(set_to_none=True)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=["quickstart", "paper"])
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--steps", type=int, default=3, help="timed updates per variant per repeat")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads")
    ap.add_argument("--compile", action="store_true",
                    help="also time the cached policy compiled (compile=true)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}, batch {args.batch}, {args.steps} steps x "
          f"{args.repeats} interleaved repeats")
    for name in args.configs:
        cfg = preset(name)
        cfg.policy.encoder.pretrained = False  # no hub; same compute
        enc = cfg.policy.encoder
        variants = {"live": Variant(cfg, args.batch, False),
                    "cached": Variant(cfg, args.batch, True)}
        if args.compile:
            variants["cached+compile"] = Variant(cfg, args.batch, True, compiled=True)
        t0 = time.perf_counter()
        token_index(variants["cached"].tokenize, variants["cached"].data[keys.POINT_CLOUD])
        build_s = (time.perf_counter() - t0) / args.batch
        warm = {}
        for k, v in variants.items():  # warm-up (lazy Adam state, allocator, compilation)
            warm[k] = v.step()
            v.tokenizer_seconds()
        steps: dict[str, list[float]] = {k: [] for k in variants}
        toks: dict[str, list[float]] = {k: [] for k in variants}
        for _ in range(args.repeats):
            for k, v in variants.items():
                steps[k] += [v.step() for _ in range(args.steps)]
                toks[k].append(v.tokenizer_seconds())
        med = {k: statistics.median(x) for k, x in steps.items()}
        tok = {k: statistics.median(x) for k, x in toks.items()}
        print(f"\n{name}: {enc.backbone} {enc.update}, {cfg.env.num_points} points, "
              f"{enc.num_tokens} tokens, k={enc.knn}, {enc.tokenizer_stages} stages")
        for k in variants:
            print(f"  {k:14s} step {med[k]:7.3f} s = {args.batch / med[k]:7.1f} samples/s | "
                  f"tokenizer fwd+bwd {tok[k]:7.3f} s = {100 * tok[k] / med[k]:5.1f} % of a step"
                  f" (min-max step {min(steps[k]):.3f}-{max(steps[k]):.3f} s)")
        print(f"  ratio cached / live samples/s = {med['live'] / med['cached']:.2f}x; "
              f"building the cache: {1e3 * build_s:.1f} ms per cloud, once per dataset")
        if args.compile:
            c = med["cached+compile"]
            print(f"  ratio cached+compile / live = {med['live'] / c:.2f}x, / cached = "
                  f"{med['cached'] / c:.2f}x; compiling (first step): "
                  f"{warm['cached+compile']:.1f} s")


if __name__ == "__main__":
    main()
