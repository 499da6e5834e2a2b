"""The point encoder of 3D Diffusion Policy (DP3, Ze et al., RSS 2024): ``dp3_encoder``.

Source layout: DP3's ``PointNetEncoderXYZ``: a per-point MLP ``3 -> 64 -> 128 -> 256``, each layer
followed by LayerNorm and ReLU, a max-pool over points, then a projection
``Linear(256, 64) -> LayerNorm(64)``. DP3 maps the (cropped) clouds to ``[-1, 1]`` per
axis with min/max limits fitted on its training clouds; here the fixed workspace box does
the same (``cfg.normalize="workspace"``, the crop box, nearly the same limits). 59,072 parameters.

With ``policy.encoder.use_color=true`` (DP3's ``use_pc_color``) it is DP3's
``PointNetEncoderXYZRGB`` instead: per-point MLP ``6 -> 64 -> 128 -> 256 -> 512`` (LayerNorm
and ReLU after the first three layers, none after the last), max-pool, ``Linear(512, 64) ->
LayerNorm(64)``, on xyz + each point's colour (DP3 feeds its colours as recorded, 0-255;
here they arrive in ``[0, 1]`` and are mapped to ``[-1, 1]``, the range of the normalised xyz).

This is the point half of DP3's observation encoder; the robot-state MLP and the
diffusion U-Net are :class:`lift3d_rl.models.diffusion.DiffusionPolicy` (method ``dp3``).
Under a plain MLP head (method ``dp3_encoder``) it is the encoder-only variant.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch
from torch import nn

from lift3d_rl.models.encoders.pointnet import PointCloudEncoder, SharedMLP

if TYPE_CHECKING:
    from lift3d_rl.config import EncoderConfig, EnvConfig


XYZ_WIDTHS = (64, 128, 256)  # DP3's PointNetEncoderXYZ
XYZRGB_WIDTHS = (64, 128, 256, 512)  # DP3's PointNetEncoderXYZRGB (no norm after the last)


class DP3Encoder(PointCloudEncoder):
    """DP3 point encoder: LayerNorm MLP, max-pool, projection to 64 channels.

    Args:
        cfg: encoder config (``use_color``: DP3's colour variant, see the module docstring).
        env_cfg: env config.
        widths: per-point MLP widths (default: DP3's, for xyz or xyz + colour).
        out_dim: projection size (DP3's ``encoder_output_dim``); ``embed_dim = out_dim``.
    """

    def __init__(
        self,
        cfg: EncoderConfig,
        env_cfg: EnvConfig,
        widths: Sequence[int] | None = None,
        out_dim: int = 64,
    ) -> None:
        super().__init__(cfg, env_cfg)
        if widths is None:
            widths = XYZRGB_WIDTHS if self.use_color else XYZ_WIDTHS
        self.mlp = SharedMLP(self.in_channels, widths, norm="layer",
                             final_act=not self.use_color)
        self.projection = nn.Sequential(nn.Linear(self.mlp.out_dim, out_dim), nn.LayerNorm(out_dim))
        self.embed_dim = out_dim

    def encode(self, xyz: torch.Tensor) -> torch.Tensor:
        """``(B, N, 3 or 6) -> (B, 64)``."""
        return self.projection(self.mlp(xyz).amax(dim=1))


def build(cfg: EncoderConfig, env_cfg: EnvConfig) -> DP3Encoder:
    """Registry entry ``dp3_encoder``."""
    return DP3Encoder(cfg, env_cfg)
