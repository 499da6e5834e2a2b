"""PointNet++ with single-scale grouping (Qi et al., NeurIPS 2017) as the paper ran it.

Source layout (the official Lift3D baseline ``lift3d/models/pointnet/model_loader.py:
Pointnet2Enc``, which runs ``models/pointnet2_cls_ssg.py:get_model(normal_channel=False)``
of ``yanx27/Pointnet_Pointnet2_pytorch`` without its classifier ``fc3``):

====== ============================ ======== ==== =================== ===========
level  centres                      radius   k    MLP (BN, ReLU each)  parameters
====== ============================ ======== ==== =================== ===========
SA1    512 (FPS)                    0.2      32   3 -> 64, 64, 128         13,248
SA2    128 (FPS)                    0.4      64   131 -> 128, 128, 256     67,456
SA3    all (one global group)       --       --   259 -> 256, 512, 1024   727,040
FC     1024-512 (BN, ReLU, Dropout 0.4), 512-256 (BN, ReLU, Dropout 0.4)  657,664
====== ============================ ======== ==== =================== ===========

1,465,408 parameters, a 256-d embedding. Each grouped neighbour's input is its offset from
the centre concatenated with its features (SA3: absolute xyz and features). Radii are in
the normalised frame (``policy.encoder.normalize``: the official code normalises each
cloud to the unit sphere). The ball query is the source's: the first ``k`` points in index
order within the radius, short groups padded with the first one found (the clouds come
out of farthest point sampling, so index order is a spread-out subset of the ball).
Fewer than 512 / 128 input points use them all as centres. With
``policy.encoder.use_color=true`` each point's colour is its input feature (the source's
``normal_channel=True`` layout: SA1 reads ``3 + 3`` channels, offset and colour).

One deliberate difference: farthest point sampling starts at index 0 (the source draws a
random start at every forward pass, in evaluation too), so an evaluation is repeatable.
Centres come from :func:`lift3d_rl.geometry.farthest_point_sample` (``backend="auto"``:
compiled fpsample on CPU).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
from torch import nn

from lift3d_rl.geometry import farthest_point_sample, gather
from lift3d_rl.models.encoders.pointnet import PointCloudEncoder, SharedMLP, point_linear_bn

if TYPE_CHECKING:
    from lift3d_rl.config import EncoderConfig, EnvConfig


@dataclass(frozen=True)
class SALevel:
    """One set-abstraction level: ``centres`` FPS centres, ball radius, k, MLP widths."""

    centres: int
    radius: float
    k: int
    widths: tuple[int, ...]


SSG_LEVELS = (
    SALevel(centres=512, radius=0.2, k=32, widths=(64, 64, 128)),
    SALevel(centres=128, radius=0.4, k=64, widths=(128, 128, 256)),
)
GLOBAL_WIDTHS = (256, 512, 1024)
FC_WIDTHS = (512, 256)


def ball_query(centres: torch.Tensor, xyz: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """The first ``k`` points (in index order) within ``radius`` of each centre.

    Short groups are padded with the group's first index (PointNet++'s rule); every centre
    must be one of the points, so a group is never empty.

    Args:
        centres: ``(B, M, 3)`` query points (a subset of ``xyz``).
        xyz: ``(B, N, 3)`` reference points.
        radius: ball radius (inclusive).
        k: neighbours per centre (``<= N``).

    Returns:
        ``(B, M, k)`` int64 indices into ``N``, ascending within each group before padding.
    """
    n = xyz.shape[1]
    if k > n:
        raise ValueError(f"k={k} exceeds the {n} points")
    inside = torch.cdist(centres, xyz) <= radius
    order = torch.arange(n, device=xyz.device).expand_as(inside)
    idx = torch.where(inside, order, n).topk(k, dim=-1, largest=False, sorted=True).values
    return torch.where(idx == n, idx[..., :1], idx)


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
        centres = gather(xyz, farthest_point_sample(xyz, min(self.level.centres, n),
                                                    backend="auto"))
        idx = ball_query(centres, xyz, self.level.radius, min(self.level.k, n))
        grouped = gather(xyz, idx) - centres.unsqueeze(2)  # (B, M, k, 3)
        if feats is not None:
            grouped = torch.cat([grouped, gather(feats, idx)], dim=-1)
        return centres, self.mlp(grouped).amax(dim=2)


class PointNet2Encoder(PointCloudEncoder):
    """PointNet++ SSG: two set-abstraction levels, a global level, FC 1024-512-256.

    Args:
        cfg: encoder config.
        env_cfg: env config.
        levels: set-abstraction levels (default :data:`SSG_LEVELS`).
        global_widths: widths of the global MLP (default :data:`GLOBAL_WIDTHS`).
        fc_widths: widths of the FC head; ``embed_dim = fc_widths[-1]`` (``()``: no head,
            ``embed_dim = global_widths[-1]``).
        dropout: dropout after each FC layer (the source's 0.4).
    """

    def __init__(
        self,
        cfg: EncoderConfig,
        env_cfg: EnvConfig,
        levels: Sequence[SALevel] = SSG_LEVELS,
        global_widths: Sequence[int] = GLOBAL_WIDTHS,
        fc_widths: Sequence[int] = FC_WIDTHS,
        dropout: float = 0.4,
    ) -> None:
        super().__init__(cfg, env_cfg)
        blocks, in_dim = [], self.in_channels - 3  # colour: the first level's point feature
        for level in levels:
            blocks.append(SetAbstraction(level, in_dim))
            in_dim = blocks[-1].out_dim
        self.levels = nn.ModuleList(blocks)
        self.global_mlp = SharedMLP(3 + in_dim, global_widths, norm="batch")
        fc: list[nn.Module] = []
        width = self.global_mlp.out_dim
        for out in fc_widths:
            fc += [point_linear_bn(width, out), nn.Dropout(dropout)]
            width = out
        self.fc = nn.Sequential(*fc)
        self.embed_dim = width

    def encode(self, xyz: torch.Tensor) -> torch.Tensor:
        """``(B, N, 3 or 6) -> (B, 256)``; channels after xyz are point features."""
        feats = xyz[..., 3:] if xyz.shape[-1] > 3 else None
        xyz = xyz[..., :3]
        for level in self.levels:
            xyz, feats = level(xyz, feats)
        assert feats is not None  # there is at least one level
        return self.fc(self.global_mlp(torch.cat([xyz, feats], dim=-1)).amax(dim=1))


def build(cfg: EncoderConfig, env_cfg: EnvConfig) -> PointNet2Encoder:
    """Registry entry ``pointnet2``."""
    return PointNet2Encoder(cfg, env_cfg)
