"""Pretrained-weight loading: first build (download into an empty cache) vs warm cache.

A loopback stand-in hub (:mod:`lift3d_rl.testing.hub`) serves random weights at the real
repo ids, file names, layouts and sizes (``timm/vit_base_patch32_clip_224.openai``
``model.safetensors``, 350 MB; ``jiayueru/Lift3d`` ``lift3d_clip_base.pth``, 351 MB, +
``ViT-B-32.pt``). For each backbone, side by side in this run:

* ``random``: ``build_backbone(name)`` (random init, no weights);
* ``cold``: ``pretrained=True`` into an empty ``HF_HOME`` (download + load; for the official
  checkpoint also the conversion);
* ``warm``: ``pretrained=True`` again (cache first: no request);
* ``offline``: the same with ``HF_HUB_OFFLINE=1``.

Loopback bandwidth is not a network's: ``cold - warm`` is the local cost of a download
(hashing, writing, the hub client), not what a real download takes.

Usage::

    python benchmarks/bench_weights.py
    python benchmarks/bench_weights.py --backbones clip_vit_b32 --repeats 3
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import torch
from safetensors.torch import save_file

from lift3d_rl.models import official
from lift3d_rl.models.backbones import build_backbone
from lift3d_rl.testing.hub import StandInHub, reload_hub_settings
from lift3d_rl.testing.weights import (
    official_stage1_state,
    random_timm_state,
    write_clip_archive,
)
from lift3d_rl.threads import torch_threads


def serve(hub: StandInHub, root: Path) -> None:
    """Write the stand-in files and register them under their real repo ids."""
    clip = root / "model.safetensors"
    save_file(random_timm_state("vit_base_patch32_clip_quickgelu_224"), str(clip))
    hub.add_file("timm/vit_base_patch32_clip_224.openai", "model.safetensors", clip)
    state = official_stage1_state()
    torch.save(state, root / official.OFFICIAL_CHECKPOINT)
    write_clip_archive(root / official.OFFICIAL_CLIP, state)
    for name in (official.OFFICIAL_CHECKPOINT, official.OFFICIAL_CLIP):
        hub.add_file(official.OFFICIAL_REPO, name, root / name)


def timed(name: str, **kwargs: object) -> float:
    t0 = time.perf_counter()
    build_backbone(name, **kwargs)
    return time.perf_counter() - t0


def bench(name: str, root: Path, hub: StandInHub, repeats: int) -> dict[str, float]:
    """Seconds per phase (median of ``repeats`` for random / warm / offline)."""
    os.environ.pop("HF_HUB_OFFLINE", None)
    os.environ["HF_HOME"] = str(root / f"hf_{name}")  # an empty cache per backbone
    reload_hub_settings()
    row = {"random": min(timed(name) for _ in range(repeats))}
    n = len(hub.requests)
    row["cold"] = timed(name, pretrained=True)
    row["requests_cold"] = len(hub.requests) - n
    row["warm"] = min(timed(name, pretrained=True) for _ in range(repeats))
    os.environ["HF_HUB_OFFLINE"] = "1"
    reload_hub_settings()
    n = len(hub.requests)
    row["offline"] = min(timed(name, pretrained=True) for _ in range(repeats))
    row["requests_offline"] = len(hub.requests) - n
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backbones", nargs="+", default=["clip_vit_b32", "lift3d_official_clip"])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, StandInHub() as hub, torch_threads(args.threads):
        root = Path(tmp)
        os.environ["HF_ENDPOINT"] = hub.url
        t0 = time.perf_counter()
        serve(hub, root)
        print(f"stand-in files written in {time.perf_counter() - t0:.1f} s")
        print(f"{'backbone':24s} {'random':>8s} {'cold':>8s} {'warm':>8s} {'offline':>8s}"
              f" {'cold/warm':>9s} {'warm/random':>11s} {'requests cold/offline':>22s}")
        for name in args.backbones:
            r = bench(name, root, hub, args.repeats)
            print(f"{name:24s} {r['random']:8.2f} {r['cold']:8.2f} {r['warm']:8.2f}"
                  f" {r['offline']:8.2f} {r['cold'] / r['warm']:9.2f}"
                  f" {r['warm'] / r['random']:11.2f}"
                  f" {int(r['requests_cold']):>14d} / {int(r['requests_offline'])}")


if __name__ == "__main__":
    main()
