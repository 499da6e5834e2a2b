"""Multi-plane positional-embedding lifting (the paper's "2D model-lifting strategy").

Each token centre (normalised to ``[-1, 1]^3``) is projected onto ``n`` virtual planes;
each projection ``(u, v) in [-1, 1]^2`` is a location on the backbone's pretrained
``G x G`` positional-embedding grid, whose *full* extent spans the plane (``u = -1`` is
the first grid column's centre, ``u = +1`` the last; ``v = +1`` is the top row). The grid
is sampled bilinearly there and the ``n`` samples are averaged: one ``C``-dim positional
embedding per token (the paper's formula). Three plane constructions
(``policy.encoder.lifting``):

``"position"`` (the default): orthographic cube faces whose in-plane orientation is
chosen so that the average keeps the token's 3D position. Why a choice is needed: the
average of lookups is a *symmetric* function of the projections, and the two faces of
an opposite pair always see the cube as mirror images (same view axis, opposite
handedness), so ``G(A c) + G(A' c)`` is unchanged by the 3D reflection that swaps the
two projections. With the textbook orientation (``"mirror"`` below) every pair's
reflection is ``x -> -x`` (left/right: ``y -> -y``), and the whole average is blind to
them. Here every face is a real view of the cube from outside (``u x v`` is the outward
normal: a camera rolled about its axis, never a reflected image), and every face but the
front is rolled by 90 degrees the same way, ``(u, v) -> (v, -u)``. Each opposite pair
still has its own symmetry, but the three differ (front/back: ``x <-> z``, right/left:
``y -> -y``, top/bottom: ``x -> -x``), so no reflection leaves the 6-plane average
unchanged, and the 2- and 4-plane sets hold at most one full pair:

======  ==========  ========  ===========================
face    seen from   (u, v)    note
======  ==========  ========  ===========================
front   -y          (x, z)    the textbook front view
top     +z          (y, -x)   textbook (x, y), rolled
right   +x          (z, -y)   textbook (y, z), rolled
left    -x          (z, y)    textbook (-y, z), rolled
back    +y          (z, x)    textbook (-x, z), rolled
bottom  -z          (y, x)    textbook (-x, y), rolled
======  ==========  ========  ===========================

The subsets of the 1/2/4/6 ablation: 1 = front; 2 = front, top (two *adjacent* faces:
together they see every axis, while front + back see none of ``y``); 4 = front, top,
right, left; 6 = all. 1 plane loses the view axis ``y`` (unavoidable). 2 planes keep
one exact collision surface: two linear views can always swap their lookups on some
plane of centres (here ``y = -z``: ``(x, y, -y)`` and ``(y, x, -x)`` get the same PE),
so centres near it are recovered less reliably. ``benchmarks/bench_lifting.py`` prints,
for every option and plane count, how well the centre is recovered from the PE alone
and how far mirrored centres move it (sin-cos and random grids);
``tests/test_model_lifting_position.py`` asserts both.

``"mirror"``: the textbook orientation used before (front ``(x, z)``, back ``(-x, z)``,
left ``(-y, z)``, right ``(y, z)``, top ``(x, y)``, bottom ``(-x, y)``; subsets 1 =
front, 2 = front/back, 4 = + left/right, 6 = all). Mirror-blind: ``PE(-x, y, z) =
PE(x, y, z)`` for 2/4/6 planes, ``PE(x, -y, z) = PE(x, y, z)`` for 2/4, and 2 planes
ignore ``y``. Kept for the ablation.

``"official"``: the official code's six perspective views (``PCViews``): Euler angles
``(k pi/2, 0, pi/2)`` for ``k = 0..3`` and ``(0, -+pi/2, pi/2)``, rotation ``Rx Ry Rz``
applied to the point, the camera 1.6 from the origin (``z -> z + 1.6``), focal length
1, ``(u, v) = (x/z, y/z)``, the official pixel offset (``-0.5`` at 224 px, a scale of
224/223 on the grid) and the official grid orientation (its ``v`` indexes rows
downwards). Only 6 planes. Deviations, on purpose: the token and channel axes kept apart
(the official reshape mixed them) and clamping at the border instead of the official
modulo wrap-around and zero padding (with workspace-normalised centres the near views
reach ``|u| = 1/0.6``). Opposite views are mirror images up to the perspective scale.

Deviation of ``"position"``/``"mirror"`` from the official code: orthographic faces that
map the workspace box onto the whole grid (the official perspective views at distance
1.6 used only the central ~3x3 cells of 7x7 for unit-sphere clouds).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

LIFTINGS = ("position", "mirror", "official")

Plane = tuple[tuple[float, float, float], tuple[float, float, float]]

# (u-axis coefficients, v-axis coefficients) on (x, y, z) for each face.
POSITION_PLANES: dict[str, Plane] = {
    "front": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "top": ((0.0, 1.0, 0.0), (-1.0, 0.0, 0.0)),
    "right": ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),
    "left": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "back": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
    "bottom": ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),
}
POSITION_SETS: dict[int, tuple[str, ...]] = {
    1: ("front",),
    2: ("front", "top"),
    4: ("front", "top", "right", "left"),
    6: ("front", "top", "right", "left", "back", "bottom"),
}
MIRROR_PLANES: dict[str, Plane] = {
    "front": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "back": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "right": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "top": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "bottom": ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
}
MIRROR_SETS: dict[int, tuple[str, ...]] = {
    1: ("front",),
    2: ("front", "back"),
    4: ("front", "back", "left", "right"),
    6: ("front", "back", "left", "right", "top", "bottom"),
}
# The default option's tables under the names used elsewhere (validation, tests).
PLANES = POSITION_PLANES
PLANE_SETS = POSITION_SETS

# The official views: Euler (x, y, z) angles, the camera distance and the pixel grid.
OFFICIAL_ANGLES: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, math.pi / 2),
    (math.pi / 2, 0.0, math.pi / 2),
    (math.pi, 0.0, math.pi / 2),
    (3 * math.pi / 2, 0.0, math.pi / 2),
    (0.0, -math.pi / 2, math.pi / 2),
    (0.0, math.pi / 2, math.pi / 2),
)
OFFICIAL_DISTANCE = 1.6
OFFICIAL_RESOLUTION = 224
OFFICIAL_NAMES = ("below", "left", "above", "right", "behind", "before")  # camera sides


def euler_xyz(x: float, y: float, z: float) -> torch.Tensor:
    """``Rx(x) @ Ry(y) @ Rz(z)`` as a ``(3, 3)`` float64 tensor (the official convention)."""
    cx, sx, cy, sy = math.cos(x), math.sin(x), math.cos(y), math.sin(y)
    cz, sz = math.cos(z), math.sin(z)
    rx = torch.tensor([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]], dtype=torch.float64)
    ry = torch.tensor([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]], dtype=torch.float64)
    rz = torch.tensor([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    return rx @ ry @ rz


def official_rotations() -> torch.Tensor:
    """The six official view rotations ``(6, 3, 3)``: a point ``p`` is seen at ``R p``."""
    rot = torch.stack([euler_xyz(*a) for a in OFFICIAL_ANGLES])
    return torch.where(rot.abs() < 1e-12, torch.zeros_like(rot), rot).float()


def plane_coordinates(centres: torch.Tensor, planes: torch.Tensor) -> torch.Tensor:
    """Project ``(B, T, 3)`` centres with ``(P, 2, 3)`` plane matrices -> ``(B, T, P, 2)``."""
    return torch.einsum("btd,pkd->btpk", centres, planes.to(centres.dtype))


def perspective_coordinates(centres: torch.Tensor, rotations: torch.Tensor) -> torch.Tensor:
    """The official views of ``(B, T, 3)`` centres -> ``(B, T, 6, 2)`` grid coordinates.

    ``(u, v)`` in this module's convention (``v`` up): the official ``grid_sample``
    coordinates are ``(x/z, y/z) * 224/223`` with its ``y`` pointing down the rows.
    """
    cam = torch.einsum("pij,btj->btpi", rotations.to(centres.dtype), centres)
    depth = cam[..., 2] + OFFICIAL_DISTANCE
    scale = OFFICIAL_RESOLUTION / (OFFICIAL_RESOLUTION - 1)
    u = cam[..., 0] / depth * scale
    v = -cam[..., 1] / depth * scale
    return torch.stack([u, v], dim=-1)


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


def plane_names(lifting: str, num_planes: int) -> tuple[str, ...]:
    """The planes of one option and count (raises a clear error for a bad pair)."""
    if lifting not in LIFTINGS:
        raise ValueError(
            f"unknown lifting {lifting!r}; expected one of {list(LIFTINGS)} "
            f"(set policy.encoder.lifting=...)"
        )
    if lifting == "official":
        if num_planes != len(OFFICIAL_NAMES):
            raise ValueError(
                f"lifting='official' has exactly 6 perspective views; got num_planes={num_planes} "
                "(set policy.encoder.num_planes=6, or lifting=position|mirror for 1/2/4 planes)"
            )
        return OFFICIAL_NAMES
    sets = POSITION_SETS if lifting == "position" else MIRROR_SETS
    if num_planes not in sets:
        raise ValueError(f"num_planes must be one of {sorted(sets)}; got {num_planes}")
    return sets[num_planes]


class MultiPlaneLifting(nn.Module):
    """Positional embeddings of 3D token centres from a 2D grid, averaged over planes.

    Args:
        num_planes: 1, 2, 4 or 6 (see :data:`POSITION_SETS`; ``"official"``: 6 only).
        lifting: ``"position"``, ``"mirror"`` or ``"official"`` (module docstring).
    """

    planes: torch.Tensor  # buffer

    def __init__(self, num_planes: int = 6, lifting: str = "position") -> None:
        super().__init__()
        self.plane_names = plane_names(lifting, num_planes)
        self.lifting = lifting
        if lifting == "official":
            mats = official_rotations()  # (6, 3, 3)
        else:
            table = POSITION_PLANES if lifting == "position" else MIRROR_PLANES
            mats = torch.tensor([table[n] for n in self.plane_names])  # (P, 2, 3)
        self.register_buffer("planes", mats, persistent=False)

    def coordinates(self, centres: torch.Tensor) -> torch.Tensor:
        """``(B, T, 3)`` centres -> ``(B, T, P, 2)`` grid coordinates (before clamping)."""
        if self.lifting == "official":
            return perspective_coordinates(centres, self.planes)
        return plane_coordinates(centres, self.planes)

    def forward(self, centres: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
        """Lift ``(B, T, 3)`` centres in ``[-1, 1]^3`` through a ``(C, G_h, G_w)`` grid.

        Returns:
            ``(B, T, C)``: token ``t``'s embedding is the mean of the grid samples at its
            own ``P`` projections.
        """
        return sample_grid(grid, self.coordinates(centres)).mean(dim=-2)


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
