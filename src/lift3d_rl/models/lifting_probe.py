"""How much of a token centre's 3D position its lifted positional embedding keeps.

Two probes on a :class:`~lift3d_rl.models.lifting.MultiPlaneLifting` and a 2D grid, used by
``tests/test_model_lifting.py`` and ``benchmarks/bench_lifting.py``:

* :func:`mirror_ratios`: how far the PE moves when a centre is mirrored along x, y or z,
  relative to the median PE distance between two unrelated random centres (0: the PE
  cannot tell a centre from its mirror image).
* :func:`recovery_accuracy`: nearest-neighbour retrieval of random centres from their PEs
  alone: each query PE is matched to the closest PE of a ``L^3`` lattice of reference
  centres spanning ``[-1, 1]^3``; a query counts as recovered when the matched lattice
  point is within one lattice step of it along every axis (the nearest lattice point is
  always within half a step).

Test grids: :func:`sincos_grid` (fixed 2D sin-cos, half the channels per axis, as MAE
decoders use; CLIP B/32's learned 7 x 7 grid has this kind of structure) and
:func:`random_grid` (i.i.d. normal cells, no structure at all).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from lift3d_rl.models.lifting import MultiPlaneLifting
from lift3d_rl.models.mae.model import sincos_2d


def sincos_grid(size: int = 7, channels: int = 768) -> torch.Tensor:
    """A fixed 2D sin-cos positional grid ``(C, G, G)`` (rows first, then columns)."""
    return sincos_2d(size, channels).T.reshape(channels, size, size).contiguous()


def random_grid(size: int = 7, channels: int = 768, seed: int = 0) -> torch.Tensor:
    """An i.i.d. normal ``(C, G, G)`` grid."""
    return torch.randn(channels, size, size, generator=torch.Generator().manual_seed(seed))


def random_centres(n: int, seed: int = 0) -> torch.Tensor:
    """``(n, 3)`` centres uniform in the normalised workspace box ``[-1, 1]^3``."""
    return torch.rand(n, 3, generator=torch.Generator().manual_seed(seed)) * 2 - 1


def lift(lifting: MultiPlaneLifting, centres: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """``(n, 3)`` centres -> ``(n, C)`` PEs."""
    return lifting(centres.unsqueeze(0), grid)[0]


def mirror_ratios(
    lifting: MultiPlaneLifting, grid: torch.Tensor, n: int = 1000, seed: int = 0
) -> tuple[float, float, float]:
    """Mean PE distance to the x-, y- and z-mirrored centre / median unrelated distance."""
    centres = random_centres(n, seed)
    pe = lift(lifting, centres, grid)
    other = lift(lifting, random_centres(n, seed + 1), grid)
    typical = (pe - other).norm(dim=-1).median()
    out = []
    for axis in range(3):
        mirrored = centres.clone()
        mirrored[:, axis] = -mirrored[:, axis]
        out.append(float((pe - lift(lifting, mirrored, grid)).norm(dim=-1).mean() / typical))
    return out[0], out[1], out[2]


@dataclass
class Recovery:
    """Retrieval of centres from their PEs (:func:`recovery_accuracy`)."""

    accuracy: float  # fraction recovered within one lattice step on every axis
    mean_error: float  # mean Euclidean error of the retrieved centre (normalised units)


def recovery_accuracy(
    lifting: MultiPlaneLifting,
    grid: torch.Tensor,
    n: int = 1000,
    lattice: int = 17,
    seed: int = 0,
) -> Recovery:
    """Nearest-neighbour retrieval of ``n`` random centres on a ``lattice^3`` reference set."""
    axis = torch.linspace(-1.0, 1.0, lattice)
    ref = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), dim=-1).reshape(-1, 3)
    queries = random_centres(n, seed)
    ref_pe = lift(lifting, ref, grid)
    match = torch.cdist(lift(lifting, queries, grid), ref_pe).argmin(dim=1)
    error = ref[match] - queries
    step = 2.0 / (lattice - 1)
    ok = error.abs().amax(dim=1) <= step * (1 + 1e-4)
    return Recovery(float(ok.float().mean()), float(error.norm(dim=1).mean()))
