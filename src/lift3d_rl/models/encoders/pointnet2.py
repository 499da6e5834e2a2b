"""PointNet++ encoder with single-scale grouping (Qi et al., NeurIPS 2017), pure torch.

The classification SSG layout: two set-abstraction levels and a global one,

====== ========================= ======== ==== =================
level  centres                   radius   k    MLP
====== ========================= ======== ==== =================
SA1    N/2 (512 of 1024), FPS    0.2      32   64, 64, 128
SA2    N/8 (128 of 1024), FPS    0.4      64   128, 128, 256
SA3    all (global max-pool)     --       --   256, 512, 1024
====== ========================= ======== ==== =================

Radii are in the normalised frame (the workspace box mapped to ``[-1, 1]^3``, or the
unit sphere). Centres come from :func:`lift3d_rl.geometry.farthest_point_sample`
(deterministic start; ``backend="auto"``: compiled fpsample on CPU); neighbourhoods are a
ball query done with :func:`lift3d_rl.geometry.knn`: the ``k`` nearest points, with those
outside the radius
replaced by the nearest one (the centre itself), which is PointNet++'s padding rule.
Each neighbour's feature is its offset from the centre concatenated with its features.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import nn

from lift3d_rl.geometry import farthest_point_sample, gather, knn
from lift3d_rl.models.encoders.pointnet import PointCloudEncoder, SharedMLP

if TYPE_CHECKING:
    from lift3d_rl.config import EncoderConfig, EnvConfig


@dataclass(frozen=True)
class SALevel:
    """One set-abstraction level: ``N * fraction`` centres, ball radius, k, MLP widths."""

    fraction: float
    radius: float
    k: int
    widths: tuple[int, ...]


SSG_LEVELS = (
    SALevel(fraction=1 / 2, radius=0.2, k=32, widths=(64, 64, 128)),
    SALevel(fraction=1 / 8, radius=0.4, k=64, widths=(128, 128, 256)),
)
GLOBAL_WIDTHS = (256, 512, 1024)


def ball_query(centres: torch.Tensor, xyz: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """Up to ``k`` neighbours within ``radius`` of each centre (padded with the nearest).

    Args:
        centres: ``(B, M, 3)`` query points (a subset of ``xyz``).
        xyz: ``(B, N, 3)`` reference points.
        radius: ball radius.
        k: neighbours per centre (``<= N``).

    Returns:
        ``(B, M, k)`` int64 indices into ``N``.
    """
    idx = knn(centres, xyz, k, backend="auto")
    dist = (gather(xyz, idx) - centres.unsqueeze(2)).norm(dim=-1)
    return torch.where(dist > radius, idx[..., :1], idx)


class SetAbstraction(nn.Module):
    """FPS centres, ball-query groups, shared MLP on ``[offset, feature]``, max over group.

    Args:
        level: the level's settings.
        in_dim: feature channels of the input points (0 for xyz only).
    """

    def __init__(self, level: SALevel, in_dim: int) -> None:
        super().__init__()
        self.level = level
        self.mlp = SharedMLP(3 + in_dim, level.widths, norm="batch")
        self.out_dim = self.mlp.out_dim

    def forward(
        self, xyz: torch.Tensor, feats: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, N, 3), (B, N, C) | None -> centres (B, M, 3), features (B, M, C_out)``."""
        n = xyz.shape[1]
        m = max(1, int(n * self.level.fraction))
        centres = gather(xyz, farthest_point_sample(xyz, m, backend="auto"))
        k = min(self.level.k, n)
        idx = ball_query(centres, xyz, self.level.radius, k)
        grouped = gather(xyz, idx) - centres.unsqueeze(2)  # (B, M, k, 3)
        if feats is not None:
            grouped = torch.cat([grouped, gather(feats, idx)], dim=-1)
        return centres, self.mlp(grouped).amax(dim=2)


class PointNet2Encoder(PointCloudEncoder):
    """PointNet++ SSG: two set-abstraction levels, then a global MLP and max-pool.

    Args:
        cfg: encoder config.
        env_cfg: env config.
        levels: set-abstraction levels (default :data:`SSG_LEVELS`).
        global_widths: widths of the global MLP; ``embed_dim = global_widths[-1]``.
    """

    def __init__(
        self,
        cfg: EncoderConfig,
        env_cfg: EnvConfig,
        levels: Sequence[SALevel] = SSG_LEVELS,
        global_widths: Sequence[int] = GLOBAL_WIDTHS,
    ) -> None:
        super().__init__(cfg, env_cfg)
        blocks, in_dim = [], 0
        for level in levels:
            blocks.append(SetAbstraction(level, in_dim))
            in_dim = blocks[-1].out_dim
        self.levels = nn.ModuleList(blocks)
        self.global_mlp = SharedMLP(3 + in_dim, global_widths, norm="batch")
        self.embed_dim = self.global_mlp.out_dim

    def encode(self, xyz: torch.Tensor) -> torch.Tensor:
        """``(B, N, 3) -> (B, 1024)``."""
        feats = None
        for level in self.levels:
            xyz, feats = level(xyz, feats)
        return self.global_mlp(torch.cat([xyz, feats], dim=-1)).amax(dim=1)


def build(cfg: EncoderConfig, env_cfg: EnvConfig) -> PointNet2Encoder:
    """Registry entry ``pointnet2``."""
    return PointNet2Encoder(cfg, env_cfg)
