"""Stage-1 MAE training step: samples/s and peak memory, tiny vs ViT-B/32, on CPU.

    python benchmarks/bench_mae.py                    # batch 16, 1 warm-up + 3 timed steps
    python benchmarks/bench_mae.py --batch 32 --threads 2

One full step of :class:`lift3d_rl.training.mae.MAEObjective` (affordance masking at
75 %, the adapted encoder on the visible patches, the frozen teacher pass for the
distillation, the decoder, both L1 losses, backward, Adam over adapters + decoder) on
synthetic 224 px frames. Each configuration runs in its own subprocess, so the peak
resident memory (``ru_maxrss``) is its own; "step memory" is the peak minus the memory
after building the model and the batch. ViT-B/32 is random-init (same compute as CLIP).
Measured side by side in one run; the ratios are what transfer across machines.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

CASES = {
    # name: (mae.* overrides, description)
    "tiny": ({"backbone": "tiny"}, "tiny ViT (width 128, 2 blocks), decoder 128 x 2"),
    "tiny_no_distill": ({"backbone": "tiny", "distill": False}, "the same, distillation off"),
    "clip_vit_b32": ({"backbone": "clip_vit_b32", "decoder_dim": 512, "decoder_depth": 8,
                      "decoder_heads": 16}, "ViT-B/32 (paper), decoder 512 x 8"),
    "clip_vit_b32_small_decoder": ({"backbone": "clip_vit_b32"},
                                   "ViT-B/32, decoder 128 x 2"),
}


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_case(name: str, batch: int, warmup: int, steps: int, threads: int) -> dict:
    """Build the model and the batch, time the steps, report throughput and memory."""
    import torch
    from tensordict import TensorDict

    from lift3d_rl import keys
    from lift3d_rl.config import MAEModelConfig, PretrainConfig
    from lift3d_rl.models.mae import build_mae
    from lift3d_rl.training.mae import MAEObjective

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = PretrainConfig()
    cfg.optim.batch_size = batch
    cfg.mae = MAEModelConfig(**CASES[name][0])
    model = build_mae(cfg.mae, 224)
    g = torch.Generator().manual_seed(0)
    n = batch * (warmup + steps)
    scores = torch.zeros(n, 49)
    scores[:, :8] = 1.0  # 8 affordance patches per frame
    data = TensorDict({
        keys.PIXELS: torch.randint(0, 256, (n, 224, 224, 3), dtype=torch.uint8, generator=g),
        keys.DEPTH: 0.3 + 2 * torch.rand(n, 224, 224, generator=g),
        keys.AFFORDANCE_SCORES: scores,
    }, batch_size=[n])
    objective = MAEObjective(cfg, model, data, data[:batch], threshold=0.5)
    before = _rss_mib()
    for i in range(warmup):
        objective.update(data[i * batch : (i + 1) * batch], step=i)
    t0 = time.perf_counter()
    for i in range(warmup, warmup + steps):
        objective.update(data[i * batch : (i + 1) * batch], step=i)
    elapsed = time.perf_counter() - t0
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    total = sum(p.numel() for p in model.parameters())
    return {"name": name, "samples_per_s": steps * batch / elapsed,
            "s_per_step": elapsed / steps, "peak_rss_mib": _rss_mib(),
            "step_mib": _rss_mib() - before, "trainable": trainable, "total": total}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cases", nargs="*", default=list(CASES))
    ap.add_argument("--case", help=argparse.SUPPRESS)  # subprocess entry point
    a = ap.parse_args()
    if a.case:
        print(json.dumps(run_case(a.case, a.batch, a.warmup, a.steps, a.threads)))
        return
    results = []
    for name in a.cases:
        cmd = [sys.executable, __file__, "--case", name, "--batch", str(a.batch),
               "--warmup", str(a.warmup), "--steps", str(a.steps), "--threads", str(a.threads)]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
        results.append(json.loads(out.strip().splitlines()[-1]))
    base = results[0]["samples_per_s"]
    print(f"stage-1 MAE step, batch {a.batch}, 224 px, 75 % masked, {a.threads} thread(s), CPU")
    print(f"{'case':28s} {'samples/s':>10s} {'s/step':>8s} {'ratio':>7s} {'peak MiB':>9s} "
          f"{'step MiB':>9s} {'trainable':>11s} {'total':>12s}")
    for r in results:
        print(f"{r['name']:28s} {r['samples_per_s']:10.2f} {r['s_per_step']:8.3f} "
              f"{r['samples_per_s'] / base:7.3f} {r['peak_rss_mib']:9.0f} {r['step_mib']:9.0f} "
              f"{r['trainable']:11,d} {r['total']:12,d}")
    for name in a.cases:
        print(f"  {name}: {CASES[name][1]}")


if __name__ == "__main__":
    main()
