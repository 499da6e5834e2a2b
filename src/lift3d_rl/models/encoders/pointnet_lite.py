"""A small PointNet for CPU quickstarts (not the paper's baseline, which is ``pointnet``).

PointNet (Qi et al., CVPR 2017) without the input/feature transform nets and without the
FC head: a shared per-point MLP ``3 -> 64 -> 128 -> 256`` (BatchNorm + ReLU) followed by a
global max-pool, as in the reference BC run (``docs/reference-run.md``); 42,496
parameters instead of the paper network's 3.46 M. With ``policy.encoder.use_color=true``
the first layer reads xyz + colour (6 channels).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch

from lift3d_rl.models.encoders.pointnet import PointCloudEncoder, SharedMLP

if TYPE_CHECKING:
    from lift3d_rl.config import EncoderConfig, EnvConfig


class PointNetLiteEncoder(PointCloudEncoder):
    """Shared MLP ``3 -> 64 -> 128 -> 256`` (BN + ReLU) and a max-pool over points
    (``6 -> ...`` with ``use_color``: xyz + colour).

    Args:
        cfg: encoder config.
        env_cfg: env config.
        widths: per-point MLP widths; ``embed_dim = widths[-1]``.
    """

    def __init__(
        self, cfg: EncoderConfig, env_cfg: EnvConfig, widths: Sequence[int] = (64, 128, 256)
    ) -> None:
        super().__init__(cfg, env_cfg)
        self.mlp = SharedMLP(self.in_channels, widths, norm="batch")
        self.embed_dim = self.mlp.out_dim

    def encode(self, xyz: torch.Tensor) -> torch.Tensor:
        """``(B, N, 3 or 6) -> (B, 256)``: per-point features, max over the N points."""
        return self.mlp(xyz).amax(dim=1)


def build(cfg: EncoderConfig, env_cfg: EnvConfig) -> PointNetLiteEncoder:
    """Registry entry ``pointnet_lite``."""
    return PointNetLiteEncoder(cfg, env_cfg)
