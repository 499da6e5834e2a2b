"""PointNet as the paper's baseline ran it, plus the base class of the point baselines.

Source layout (the official Lift3D baseline ``lift3d/models/pointnet/model_loader.py:
PointnetEnc``, which runs ``models/pointnet_cls.py:get_model(normal_channel=False)`` of
``yanx27/Pointnet_Pointnet2_pytorch`` without its classifier ``fc3``), Qi et al., CVPR 2017:

=================== ==========================================================================
input transform     T-Net(3): shared MLP 3-64-128-1024 (BN, ReLU), max-pool, FC 1024-512-256
                    (BN, ReLU), FC 256-9 + identity -> ``points @ T`` (3x3)
shared MLP 1        3-64 (BN, ReLU)
feature transform   T-Net(64) on the 64-d point features (64x64)
shared MLP 2        64-128 (BN, ReLU), 128-1024 (BN, *no* ReLU), max-pool over points -> 1024
FC head             1024-512 (BN, ReLU); 512-256, Dropout(0.4), BN, ReLU -> 256-d embedding
=================== ==========================================================================

With ``policy.encoder.use_color=true`` the points carry their colour as 3 more channels
(the source's ``normal_channel=True`` layout: the input T-Net reads all 6 channels, its
3 x 3 transform turns the xyz only, and shared MLP 1 reads 6).

3,461,193 parameters (3 x 3 T-Net 803,081; 64 x 64 T-Net 1,857,344). Per-point
``Conv1d(k=1)`` layers are ``Linear`` layers over the last axis here (the same weights).
The official BC objective has no feature-transform regulariser (only the action MSE), so
none is added. The small CPU variant (shared MLP 3-64-128-256) is ``pointnet_lite``.

:class:`PointCloudEncoder` holds what every point baseline shares: the observation key,
the sample-independent normalisation of world-frame points, the optional per-point colour
(``use_color``) and the handling of leading batch dimensions. Subclasses implement
:meth:`PointCloudEncoder.encode`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch
from torch import nn

from lift3d_rl.geometry import NORMALIZATIONS, normalize_points
from lift3d_rl.keys import POINT_CLOUD, POINT_RGB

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
    """Base of the point-cloud baselines: normalisation, optional colour, batch handling.

    Args:
        cfg: encoder config (reads ``normalize`` and ``use_color``).
        env_cfg: env config (reads ``crop_low``/``crop_high``, the workspace box).

    Attributes:
        in_keys: ``[POINT_CLOUD]``, or ``[POINT_CLOUD, POINT_RGB]`` with ``use_color``.
        in_channels: channels per point :meth:`encode` receives: 3 (xyz), 6 with
            ``use_color`` (xyz, then the colour mapped from ``[0, 1]`` to ``[-1, 1]``, the
            range of normalised workspace coordinates).
        embed_dim: size of the embedding (set by subclasses).
    """

    embed_dim: int
    crop_low: torch.Tensor  # buffers: the workspace box
    crop_high: torch.Tensor

    def __init__(self, cfg: EncoderConfig, env_cfg: EnvConfig) -> None:
        super().__init__()
        if cfg.normalize not in NORMALIZATIONS:
            raise ValueError(
                f"unknown point normalisation {cfg.normalize!r}; expected one of "
                f"{list(NORMALIZATIONS)} (set policy.encoder.normalize=...)"
            )
        self.use_color = bool(getattr(cfg, "use_color", False))
        self.in_keys: list[NestedKey] = [POINT_CLOUD, POINT_RGB] if self.use_color else [
            POINT_CLOUD]
        self.in_channels = 6 if self.use_color else 3
        self.normalize = cfg.normalize
        self.register_buffer("crop_low", torch.tensor(env_cfg.crop_low, dtype=torch.float32))
        self.register_buffer("crop_high", torch.tensor(env_cfg.crop_high, dtype=torch.float32))

    def forward(self, points: torch.Tensor, colors: torch.Tensor | None = None) -> torch.Tensor:
        """Embed a batch of clouds.

        Args:
            points: ``(*batch, N, 3)`` float world-frame points (metres); any number of
                leading batch dimensions, including none.
            colors: ``(*batch, N, 3)`` colour of each point in ``[0, 1]`` (``point_rgb``);
                required with ``use_color``, not accepted without it.

        Returns:
            ``(*batch, embed_dim)`` embeddings.
        """
        if points.dim() < 2 or points.shape[-1] != 3:
            raise ValueError(
                f"{type(self).__name__} expects points of shape (*batch, N, 3); "
                f"got {tuple(points.shape)}"
            )
        name = type(self).__name__
        if self.use_color and colors is None:
            raise ValueError(f"{name} was built with policy.encoder.use_color=true but got no "
                             f"point colours ({POINT_RGB!r}); give the data per-point colour "
                             "(env.point_rgb=true, or a 6-channel DP3 cloud) or set "
                             "policy.encoder.use_color=false")
        if colors is not None and not self.use_color:
            raise ValueError(f"{name} was built without colour (policy.encoder.use_color="
                             "false) but got point colours; set use_color=true to use them")
        batch_shape = points.shape[:-2]
        flat = points.reshape(-1, *points.shape[-2:]).float()
        feats = normalize_points(flat, self.normalize, self.crop_low, self.crop_high)
        if colors is not None:
            if colors.shape != points.shape:
                raise ValueError(f"{name}: point colours {tuple(colors.shape)} do not match "
                                 f"the points {tuple(points.shape)}")
            rgb = colors.reshape(flat.shape).to(feats.dtype) * 2 - 1
            feats = torch.cat([feats, rgb], dim=-1)
        return self.encode(feats).reshape(*batch_shape, self.embed_dim)

    @abstractmethod
    def encode(self, xyz: torch.Tensor) -> torch.Tensor:
        """Embed normalised clouds ``(B, N, in_channels) -> (B, embed_dim)`` (each
        subclass's network); channels 0-2 are xyz, 3-5 the colour with ``use_color``."""


def point_linear_bn(in_dim: int, out_dim: int, relu: bool = True) -> nn.Sequential:
    """``Linear -> BatchNorm (-> ReLU)`` over the last axis of ``(..., in_dim)`` tensors."""
    layers: list[nn.Module] = [nn.Linear(in_dim, out_dim), _PointBatchNorm(out_dim)]
    if relu:
        layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class TransformNet(nn.Module):
    """PointNet's T-Net: predicts a ``k x k`` transform of the points (or point features).

    Shared MLP ``k-64-128-1024`` (BN, ReLU), max-pool, FC ``1024-512-256`` (BN, ReLU), FC
    ``256 -> k*k`` plus the identity (default init, as in the source: the transform starts
    near, not at, the identity).

    Args:
        k: size of the transformed features (3 for xyz, 64 for point features).
        in_dim: channels it reads (default ``k``; 6 for xyz + colour, of which it turns xyz).

    Input ``(B, N, in_dim)``, output ``(B, k, k)``.
    """

    def __init__(self, k: int, in_dim: int | None = None) -> None:
        super().__init__()
        self.k = k
        self.mlp = SharedMLP(k if in_dim is None else in_dim, (64, 128, 1024), norm="batch")
        self.fc = nn.Sequential(point_linear_bn(1024, 512), point_linear_bn(512, 256))
        self.out = nn.Linear(256, k * k)
        self.register_buffer("identity", torch.eye(k).flatten(), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, N, in_dim) -> (B, k, k)``."""
        pooled = self.mlp(x).amax(dim=1)
        return (self.out(self.fc(pooled)) + self.identity).view(-1, self.k, self.k)


class PointNetEncoder(PointCloudEncoder):
    """The paper's PointNet: input and feature T-Nets, 1024-d max-pool, FC 1024-512-256.

    Layout in the module docstring; reads per-point colour with ``use_color``. Train-mode
    outputs depend on the batch (BatchNorm) and on dropout; eval mode is deterministic and
    per-sample.

    Args:
        cfg: encoder config.
        env_cfg: env config.
        dropout: dropout before the last BatchNorm (the source's 0.4).
    """

    def __init__(self, cfg: EncoderConfig, env_cfg: EnvConfig, dropout: float = 0.4) -> None:
        super().__init__(cfg, env_cfg)
        self.input_transform = TransformNet(3, self.in_channels)
        self.mlp1 = SharedMLP(self.in_channels, (64,), norm="batch")
        self.feature_transform = TransformNet(64)
        self.mlp2 = nn.Sequential(point_linear_bn(64, 128), point_linear_bn(128, 1024, relu=False))
        self.fc1 = point_linear_bn(1024, 512)
        self.fc2 = nn.Linear(512, 256)
        self.dropout = nn.Dropout(dropout)
        self.bn2 = nn.BatchNorm1d(256)
        self.embed_dim = 256

    def encode(self, xyz: torch.Tensor) -> torch.Tensor:
        """``(B, N, 3 or 6) -> (B, 256)``: the input transform turns xyz; colour rides along."""
        x = torch.bmm(xyz[..., :3], self.input_transform(xyz))
        x = self.mlp1(torch.cat([x, xyz[..., 3:]], dim=-1))
        x = torch.bmm(x, self.feature_transform(x))
        x = self.mlp2(x).amax(dim=1)
        return torch.relu(self.bn2(self.dropout(self.fc2(self.fc1(x)))))


def build(cfg: EncoderConfig, env_cfg: EnvConfig) -> PointNetEncoder:
    """Registry entry ``pointnet``."""
    return PointNetEncoder(cfg, env_cfg)
