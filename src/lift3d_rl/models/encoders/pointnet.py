"""PointNet baseline encoder, plus the base class shared by the point-cloud baselines.

PointNet (Qi et al., CVPR 2017) without the input/feature transform nets: a shared
per-point MLP ``3 -> 64 -> 128 -> 256`` (BatchNorm + ReLU) followed by a global max-pool,
as in the reference BC run (``notes/bc-reference-run.md``).

:class:`PointCloudEncoder` holds what every point baseline shares: the observation key,
the sample-independent normalisation of world-frame points and the handling of leading
batch dimensions. Subclasses implement :meth:`PointCloudEncoder.encode`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch
from torch import nn

from lift3d_rl.geometry import NORMALIZATIONS, normalize_points
from lift3d_rl.keys import POINT_CLOUD

if TYPE_CHECKING:
    from tensordict.utils import NestedKey

    from lift3d_rl.config import EncoderConfig, EnvConfig

NORMS = ("batch", "layer", "none")


class SharedMLP(nn.Sequential):
    """Per-point MLP over the last dimension: ``[Linear -> norm -> ReLU] * len(widths)``.

    Args:
        in_dim: input channels.
        widths: output channels of each layer.
        norm: ``"batch"`` (BatchNorm over all points), ``"layer"`` or ``"none"``.
        final_act: apply norm + ReLU after the last layer too.

    Input ``(..., in_dim)``, output ``(..., widths[-1])``.
    """

    def __init__(
        self, in_dim: int, widths: Sequence[int], norm: str = "batch", final_act: bool = True
    ) -> None:
        if norm not in NORMS:
            raise ValueError(f"unknown norm {norm!r}; expected one of {list(NORMS)}")
        layers: list[nn.Module] = []
        for i, width in enumerate(widths):
            layers.append(nn.Linear(in_dim, width))
            if final_act or i < len(widths) - 1:
                if norm == "batch":
                    layers.append(_PointBatchNorm(width))
                elif norm == "layer":
                    layers.append(nn.LayerNorm(width))
                layers.append(nn.ReLU())
            in_dim = width
        super().__init__(*layers)
        self.out_dim = in_dim


class _PointBatchNorm(nn.BatchNorm1d):
    """BatchNorm1d over the last dimension of a ``(..., C)`` tensor."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.reshape(-1, x.shape[-1])).reshape(x.shape)


class PointCloudEncoder(nn.Module, ABC):
    """Base of the point-cloud baselines: normalisation and batch handling.

    Args:
        cfg: encoder config (reads ``normalize``).
        env_cfg: env config (reads ``crop_low``/``crop_high``, the workspace box).

    Attributes:
        in_keys: ``[POINT_CLOUD]``.
        embed_dim: size of the embedding (set by subclasses).
    """

    embed_dim: int

    def __init__(self, cfg: EncoderConfig, env_cfg: EnvConfig) -> None:
        super().__init__()
        if cfg.normalize not in NORMALIZATIONS:
            raise ValueError(
                f"unknown point normalisation {cfg.normalize!r}; expected one of "
                f"{list(NORMALIZATIONS)} (set policy.encoder.normalize=...)"
            )
        self.in_keys: list[NestedKey] = [POINT_CLOUD]
        self.normalize = cfg.normalize
        self.register_buffer("crop_low", torch.tensor(env_cfg.crop_low, dtype=torch.float32))
        self.register_buffer("crop_high", torch.tensor(env_cfg.crop_high, dtype=torch.float32))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """Embed a batch of clouds.

        Args:
            points: ``(*batch, N, 3)`` float world-frame points (metres); any number of
                leading batch dimensions, including none.

        Returns:
            ``(*batch, embed_dim)`` embeddings.
        """
        if points.dim() < 2 or points.shape[-1] != 3:
            raise ValueError(
                f"{type(self).__name__} expects points of shape (*batch, N, 3); "
                f"got {tuple(points.shape)}"
            )
        batch_shape = points.shape[:-2]
        flat = points.reshape(-1, *points.shape[-2:]).float()
        xyz = normalize_points(flat, self.normalize, self.crop_low, self.crop_high)
        return self.encode(xyz).reshape(*batch_shape, self.embed_dim)

    @abstractmethod
    def encode(self, xyz: torch.Tensor) -> torch.Tensor:
        """Embed normalised clouds ``(B, N, 3) -> (B, embed_dim)`` (each subclass's network)."""


class PointNetEncoder(PointCloudEncoder):
    """PointNet: shared MLP ``3 -> 64 -> 128 -> 256`` (BN + ReLU) and a max-pool over points.

    Args:
        cfg: encoder config.
        env_cfg: env config.
        widths: per-point MLP widths; ``embed_dim = widths[-1]``.
    """

    def __init__(
        self, cfg: EncoderConfig, env_cfg: EnvConfig, widths: Sequence[int] = (64, 128, 256)
    ) -> None:
        super().__init__(cfg, env_cfg)
        self.mlp = SharedMLP(3, widths, norm="batch")
        self.embed_dim = self.mlp.out_dim

    def encode(self, xyz: torch.Tensor) -> torch.Tensor:
        """``(B, N, 3) -> (B, 256)``: per-point features, max over the N points."""
        return self.mlp(xyz).amax(dim=1)


def build(cfg: EncoderConfig, env_cfg: EnvConfig) -> PointNetEncoder:
    """Registry entry ``pointnet``."""
    return PointNetEncoder(cfg, env_cfg)
