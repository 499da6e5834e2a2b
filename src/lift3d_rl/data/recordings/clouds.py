"""Clouds of recorded frames, made with the simulator stack's own transforms.

:class:`CloudBuilder`: each camera's stored depth -> metres
(:meth:`CloudBuilder.to_metres`), one :class:`~lift3d_rl.envs.transforms.DepthToPointCloud`
per calibrated camera (invalid depth, far readings and the world-frame crop box become NaN
rows), the cameras' rows concatenated (fusion), then
:class:`~lift3d_rl.envs.transforms.FarthestPointSample` keeps ``num_points``.
:func:`sample_recorded_cloud` does the crop and FPS for clouds recorded as points (DP3),
:func:`sample_recorded_points` the same with each point's colour. The importer and a
deployed policy both use these, so a robot's new frames become clouds exactly as the
training data did.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.cameras import CameraRig
from lift3d_rl.envs.transforms import CropBox, DepthToPointCloud, FarthestPointSample

__all__ = ["CloudBuilder", "sample_recorded_cloud", "sample_recorded_points"]


class CloudBuilder:
    """Depth of calibrated cameras -> one fused, cropped, FPS-sampled cloud per frame.

    Uses the simulator stack's transforms on each frame: one
    :class:`~lift3d_rl.envs.transforms.DepthToPointCloud` per camera (with its
    :class:`~lift3d_rl.cameras.CalibratedCamera`, the crop box inside), the rows
    of all cameras concatenated, then one
    :class:`~lift3d_rl.envs.transforms.FarthestPointSample`.

    Args:
        calibration: the cameras (their ``depth_scale`` and ``depth_range`` apply).
        num_points: points per output cloud.
        crop_low: optional crop box in the calibration's frame, its low corner.
        crop_high: its high corner.
        fps_method: FPS method of the sampler.
    """

    def __init__(self, calibration: CameraRig, num_points: int, *,
                 crop_low: Sequence[float] | None = None,
                 crop_high: Sequence[float] | None = None, fps_method: str = "bucket") -> None:
        self.calibration = calibration
        self.to_cloud = [
            DepthToPointCloud(cam, crop_low=crop_low, crop_high=crop_high,
                              depth_key=f"depth_{i}", out_key=f"cloud_{i}", far_fraction=1.0)
            for i, cam in enumerate(calibration.pinholes())]
        self.sample = FarthestPointSample(num_points, companion_keys=(), method=fps_method)
        self.num_points = num_points

    def to_metres(self, raw: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Each camera's stored depth (its units, ``(..., H, W)``) -> float32 metres, readings
        outside its ``depth_range`` set to 0 (no point), in calibration order."""
        return [cal.to_metres(r) for cal, r in zip(self.calibration.cameras, raw, strict=True)]

    def per_pixel(self, depth_m: Sequence[np.ndarray]) -> torch.Tensor:
        """``(sum_c H_c W_c, 3)`` world points (NaN rows: no point) of one frame."""
        td = TensorDict({f"depth_{i}": torch.from_numpy(np.ascontiguousarray(d))
                         for i, d in enumerate(depth_m)})
        for t in self.to_cloud:
            td = t(td)
        return torch.cat([td.get(f"cloud_{i}") for i in range(len(self.to_cloud))], 0)

    def __call__(self, depth_m: Sequence[np.ndarray]) -> tuple[torch.Tensor, int]:
        """One frame: metric depth per camera -> ``((num_points, 3), valid point count)``."""
        td = self.sample(TensorDict({keys.POINT_CLOUD: self.per_pixel(depth_m)}))
        return td.get(keys.POINT_CLOUD), int(td.get(keys.NUM_VALID_POINTS))



def sample_recorded_cloud(points: np.ndarray | torch.Tensor, num_points: int, *,
                          crop_low: Sequence[float] | None, crop_high: Sequence[float] | None,
                          fps_method: str = "bucket") -> tuple[torch.Tensor, torch.Tensor]:
    """A cloud recorded as points ``(P, 3 or more)`` (DP3): xyz cropped to the box (when
    given), then FPS to ``num_points``, with the simulator stack's transforms. Returns
    ``((num_points, 3), (1,) valid point count)``; channels after xyz are not kept (see
    :func:`sample_recorded_points` for per-point colour)."""
    cloud, _, count = sample_recorded_points(points, None, num_points, crop_low=crop_low,
                                             crop_high=crop_high, fps_method=fps_method)
    return cloud, count


def sample_recorded_points(points: np.ndarray | torch.Tensor,
                           colors: np.ndarray | torch.Tensor | None, num_points: int, *,
                           crop_low: Sequence[float] | None, crop_high: Sequence[float] | None,
                           fps_method: str = "bucket"
                           ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """:func:`sample_recorded_cloud` with each point's colour ``(P, 3)`` (or None) kept
    alongside: the colours of the sampled points are gathered with the same indices.
    Returns ``((num_points, 3), (num_points, 3) or None, (1,) valid point count)``."""
    pts = torch.as_tensor(np.asarray(points[..., :3], dtype=np.float32))
    td = TensorDict({keys.POINT_CLOUD: pts})
    if colors is not None:
        td.set(keys.POINT_RGB, torch.as_tensor(np.asarray(colors, dtype=np.float32)))
    if crop_low is not None and crop_high is not None:
        td = CropBox(crop_low, crop_high)(td)  # NaN rows; the colours stay, FPS drops them
    td = FarthestPointSample(num_points, method=fps_method)(td)
    return (td.get(keys.POINT_CLOUD), td.get(keys.POINT_RGB, None),
            td.get(keys.NUM_VALID_POINTS))
