"""Random weight files at the real key layouts and shapes (stand-ins for hub downloads).

* :func:`official_stage1_state` -- ``lift3d_clip_base.pth`` as the official loader expects it
  (``Lift3dCLIP`` after ``apply_lora``: 337 entries at width 768 / 12 blocks, LoRA r = 2
  with ``B != 0``, the Point-PN tokenizer, CLIP's unused image stem).
* :func:`write_clip_archive` -- ``ViT-B-32.pt`` as a TorchScript archive with OpenAI's key
  names for the parts that matter (``visual.positional_embedding``, per-block
  ``visual.transformer.resblocks.i.attn.in_proj_weight``), float16 like OpenAI's release.
* :func:`random_timm_state` -- any timm architecture's state dict (e.g. what
  ``timm/vit_base_patch32_clip_224.openai`` serves), random values.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn

_Randn = Callable[..., torch.Tensor]


def _point_pn(width: int, randn: _Randn) -> dict[str, torch.Tensor]:
    """The official Point-PN tokenizer's 62 tensors (``patch_embed.EncP.*``)."""
    out: dict[str, torch.Tensor] = {}

    def bn(p: str, c: int) -> None:
        out.update({p + "weight": 1 + randn(c), p + "bias": randn(c), p + "running_mean": randn(c),
                    p + "running_var": 1 + randn(c).abs(),
                    p + "num_batches_tracked": torch.tensor(3)})

    out["patch_embed.EncP.raw_point_embed.net.0.weight"] = randn(96, 3, 1)
    bn("patch_embed.EncP.raw_point_embed.net.1.", 96)
    units = [("0.linear2.0", 96, 192), ("0.linear2.1", 96, 192), ("1.linear2.0", 192, 384),
             ("2.linear2.0", 32, width)]
    for unit, hidden, io in units:
        p = f"patch_embed.EncP.LGA_list.{unit}."
        for net, (o, i) in (("net1", (hidden, io)), ("net2", (io, hidden))):
            out[f"{p}{net}.0.weight"], out[f"{p}{net}.0.bias"] = randn(o, i, 1, 1), randn(o)
            bn(f"{p}{net}.1.", o)
    return out


def official_stage1_state(
    width: int = 768, depth: int = 12, rank: int = 2, grid: int = 7, seed: int = 0
) -> dict[str, torch.Tensor]:
    """A random ``lift3d_clip_base.pth`` state dict in the official layout (float32)."""
    gen = torch.Generator().manual_seed(seed)

    def randn(*shape: int, std: float = 0.02) -> torch.Tensor:
        return std * torch.randn(*shape, generator=gen)

    s = {"cls_token": randn(1, 1, width, std=0.5), "cls_pos": randn(1, 1, width, std=0.5),
         "class_embedding": randn(width), "positional_embedding": randn(grid * grid + 1, width)}
    s.update(_point_pn(width, randn))
    for i in range(depth):
        p = f"resblocks.{i}."
        for n in "qkv":
            s[p + f"attn.{n}_proj.weight"] = randn(width, width, std=0.05)
            s[p + f"attn.{n}_proj.bias"] = randn(width)
            s[p + f"attn.{n}_proj.w_lora_A"] = randn(rank, width, std=1 / math.sqrt(width))
            s[p + f"attn.{n}_proj.w_lora_B"] = randn(width, rank, std=0.1)
        s[p + "attn.proj.weight"], s[p + "attn.proj.bias"] = randn(width, width), randn(width)
        for ln in ("ln_1", "ln_2"):
            s[p + ln + ".weight"], s[p + ln + ".bias"] = 1 + randn(width, std=0.1), randn(width)
        s[p + "mlp.c_fc.weight"], s[p + "mlp.c_fc.bias"] = randn(4 * width, width), randn(4 * width)
        s[p + "mlp.c_proj.weight"], s[p + "mlp.c_proj.bias"] = randn(width, 4 * width), randn(width)
    s["norm.weight"], s["norm.bias"] = 1 + randn(width, std=0.1), randn(width)
    s["conv1.weight"] = randn(width, 3, 32, 32)
    for ln in ("ln_pre", "ln_post"):
        s[ln + ".weight"], s[ln + ".bias"] = 1 + randn(width), randn(width)
    return s


class _Attn(nn.Module):
    def __init__(self, weight: torch.Tensor) -> None:
        super().__init__()
        self.in_proj_weight = nn.Parameter(weight)


class _Transformer(nn.Module):
    def __init__(self, weights: list[torch.Tensor]) -> None:
        super().__init__()
        self.resblocks = nn.ModuleList(nn.Module() for _ in weights)
        for block, weight in zip(self.resblocks, weights, strict=True):
            block.attn = _Attn(weight)


class _Visual(nn.Module):
    def __init__(self, pos: torch.Tensor, weights: list[torch.Tensor]) -> None:
        super().__init__()
        self.positional_embedding = nn.Parameter(pos)
        self.transformer = _Transformer(weights)


class _Clip(nn.Module):
    """The parts of OpenAI's CLIP archive read here, under OpenAI's key names."""

    def __init__(self, pos: torch.Tensor, weights: list[torch.Tensor]) -> None:
        super().__init__()
        self.visual = _Visual(pos, weights)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.visual.positional_embedding.float().sum()


def write_clip_archive(
    path: str | Path, state: dict[str, torch.Tensor], grid: int = 7, seed: int = 1
) -> torch.Tensor:
    """Write a ``ViT-B-32.pt`` TorchScript archive whose q/k/v are ``state``'s base weights.

    Args:
        path: where to write.
        state: an official stage-1 state dict (its ``resblocks.i.attn.{q,k,v}_proj.weight``
            become CLIP's ``in_proj_weight``, i.e. an unmerged release).
        grid: positional-embedding grid side (7 for ViT-B/32 at 224 px).
        seed: seed of the random positional embedding.

    Returns:
        The stored ``visual.positional_embedding`` ``(1 + grid**2, D)`` as float32.
    """
    blocks = sorted({int(k.split(".")[1]) for k in state if k.startswith("resblocks.")})
    weights = [torch.cat([state[f"resblocks.{i}.attn.{n}_proj.weight"] for n in "qkv"]).half()
               for i in blocks]
    width = weights[0].shape[1]
    gen = torch.Generator().manual_seed(seed)
    pos = (0.02 * torch.randn(grid * grid + 1, width, generator=gen)).half()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # torch.jit.script is deprecated
        torch.jit.script(_Clip(pos, weights)).save(str(path))
    return pos.float()


def random_timm_state(
    timm_name: str, *, seed: int = 0, dtype: torch.dtype = torch.float32, **kwargs: Any
) -> dict[str, torch.Tensor]:
    """Random tensors at the shapes of ``timm.create_model(timm_name, **kwargs).state_dict()``."""
    import timm

    with torch.device("meta"):  # shapes only, no initialisation cost
        model = timm.create_model(timm_name, **kwargs)
    shapes = {k: v.shape for k, v in model.state_dict().items()}
    gen = torch.Generator().manual_seed(seed)
    return {k: (0.02 * torch.randn(s, generator=gen)).to(dtype) for k, s in shapes.items()}
