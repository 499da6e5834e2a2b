"""Multi-plane positional-embedding lifting (the paper's "2D model-lifting strategy").

Each token centre (normalised to ``[-1, 1]^3``) is projected orthographically onto ``n``
faces of the cube ``[-1, 1]^3``; each projection ``(u, v) in [-1, 1]^2`` is a location on
the backbone's pretrained ``G x G`` positional-embedding grid, whose *full* extent spans
the face (``u = -1`` is the first grid column's centre, ``u = +1`` the last; ``v = +1`` is
the top row). The grid is sampled bilinearly there and the ``n`` samples are averaged:
one ``C``-dim positional embedding per token.

Deviations from the official code, on purpose: orthographic cube faces that map the
workspace box onto the whole grid (the official perspective views at distance 1.6 used
only the central ~3x3 cells of 7x7), clamping at the border (no modulo wrap-around), and
the token and channel axes kept apart (the official reshape mixed them).

Faces (world axes: x right, y away from the robot, z up; ``u`` to the viewer's right,
``v`` up): front (seen from -y): (x, z); back (from +y): (-x, z); left (from -x):
(-y, z); right (from +x): (y, z); top (from +z, up = +y): (x, y); bottom (from -z):
(-x, y). The paper's ablation subsets: 1 = front; 2 = front, back; 4 = front, back, left,
right; 6 = all.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

# (u-axis coefficients, v-axis coefficients) on (x, y, z) for each face.
PLANES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "front": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "back": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "right": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "top": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "bottom": ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
}
PLANE_SETS: dict[int, tuple[str, ...]] = {
    1: ("front",),
    2: ("front", "back"),
    4: ("front", "back", "left", "right"),
    6: ("front", "back", "left", "right", "top", "bottom"),
}


def plane_coordinates(centres: torch.Tensor, planes: torch.Tensor) -> torch.Tensor:
    """Project ``(B, T, 3)`` centres with ``(P, 2, 3)`` plane matrices -> ``(B, T, P, 2)``."""
    return torch.einsum("btd,pkd->btpk", centres, planes.to(centres.dtype))


def sample_grid(grid: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """Bilinear lookup of a ``(C, G_h, G_w)`` grid at ``(..., 2)`` face coordinates.

    ``uv`` is clamped to ``[-1, 1]`` (border, no wrap-around); ``u`` indexes columns left to
    right and ``v`` rows bottom to top (``v = 1`` is row 0).

    Returns:
        ``(..., C)``.
    """
    lead = uv.shape[:-1]
    uv = uv.clamp(-1.0, 1.0).reshape(1, -1, 1, 2)
    xy = torch.stack([uv[..., 0], -uv[..., 1]], dim=-1)  # grid_sample's y points down
    out = F.grid_sample(
        grid.unsqueeze(0).to(uv.dtype), xy, mode="bilinear", padding_mode="border",
        align_corners=True,
    )  # (1, C, L, 1)
    return out[0, :, :, 0].transpose(0, 1).reshape(*lead, grid.shape[0])


class MultiPlaneLifting(nn.Module):
    """Positional embeddings of 3D token centres from a 2D grid, averaged over planes.

    Args:
        num_planes: 1, 2, 4 or 6 (see :data:`PLANE_SETS`).
    """

    def __init__(self, num_planes: int = 6) -> None:
        super().__init__()
        if num_planes not in PLANE_SETS:
            raise ValueError(f"num_planes must be one of {sorted(PLANE_SETS)}; got {num_planes}")
        self.plane_names = PLANE_SETS[num_planes]
        mats = torch.tensor([PLANES[n] for n in self.plane_names])  # (P, 2, 3)
        self.register_buffer("planes", mats, persistent=False)

    def forward(self, centres: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
        """Lift ``(B, T, 3)`` centres in ``[-1, 1]^3`` through a ``(C, G_h, G_w)`` grid.

        Returns:
            ``(B, T, C)``: token ``t``'s embedding is the mean of the grid samples at its
            own ``P`` projections.
        """
        return sample_grid(grid, plane_coordinates(centres, self.planes)).mean(dim=-2)


class LearnedPositionalEmbedding(nn.Module):
    """The ablation's "newly learned" PE: an MLP on the centre coordinates (3 -> C).

    Args:
        dim: embedding width.
        hidden: hidden width.
    """

    def __init__(self, dim: int, hidden: int = 128) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(3, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, centres: torch.Tensor, grid: torch.Tensor | None = None) -> torch.Tensor:
        """``(B, T, 3)`` -> ``(B, T, dim)``; ``grid`` is ignored (same call as lifting)."""
        return self.mlp(centres)
