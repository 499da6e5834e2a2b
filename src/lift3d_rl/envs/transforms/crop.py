"""World-frame workspace crop: points outside an axis-aligned box become NaN rows."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite

from lift3d_rl import keys
from lift3d_rl.cameras.pinhole import box_mask
from lift3d_rl.envs.transforms._base import ObservationStepTransform

__all__ = ["CropBox", "check_box"]


def check_box(low: Sequence[float], high: Sequence[float]) -> tuple[list[float], list[float]]:
    """Validate a crop box; returns ``(low, high)`` as float lists.

    Raises:
        ValueError: not three finite values each, or ``low >= high`` on some axis (a NaN
            corner would compare False everywhere and pass that test).
    """
    low_l, high_l = [float(v) for v in low], [float(v) for v in high]
    if len(low_l) != 3 or len(high_l) != 3:
        raise ValueError(f"crop box needs 3 values per corner; got low={low!r}, high={high!r}")
    if not all(math.isfinite(v) for v in (*low_l, *high_l)):
        raise ValueError(
            f"crop box corners must be finite numbers (metres); got low={low_l}, high={high_l}; "
            "use a large finite bound for an open axis (EnvConfig.crop_low/crop_high)"
        )
    if any(lo >= hi for lo, hi in zip(low_l, high_l, strict=True)):
        raise ValueError(f"crop box must have low < high on every axis; got {low_l} / {high_l}")
    return low_l, high_l


class CropBox(ObservationStepTransform):
    """Replace points outside a world-frame box by NaN rows (static shape ``(..., M, 3)``).

    Works on env outputs, batched tensors and replay-buffer samples alike (no simulator).
    Rows that are already NaN stay NaN. :class:`FarthestPointSample` then drops the NaN
    rows. Keeping the shape static is what lets each stage be a separate TorchRL transform
    with a fixed spec.

    Args:
        low: ``(3,)`` lower corner in metres (world frame).
        high: ``(3,)`` upper corner in metres.
        in_keys: point keys to crop (default ``[point_cloud]``); for replay buffers list
            ``("next", point_cloud)`` too.

    Examples:
        >>> t = CropBox([-0.6, 0.25, 0.005], [0.6, 1.0, 0.9])
        >>> td = TensorDict({"point_cloud": torch.tensor([[0.0, 0.5, 0.1], [0.0, 0.5, -0.2]])})
        >>> t(td)["point_cloud"][1].isnan().all()
        tensor(True)
    """

    def __init__(
        self,
        low: Sequence[float],
        high: Sequence[float],
        in_keys: Sequence[Any] | None = None,
    ) -> None:
        in_keys = list(in_keys) if in_keys is not None else [keys.POINT_CLOUD]
        super().__init__(in_keys=in_keys, out_keys=in_keys)
        self.low, self.high = check_box(low, high)

    def _apply_transform(self, points: torch.Tensor) -> torch.Tensor:
        if points.shape[-1] != 3:
            raise ValueError(f"points must have shape (..., M, 3); got {tuple(points.shape)}")
        inside = box_mask(points[..., 0], points[..., 1], points[..., 2], self.low, self.high)
        return torch.where(inside.unsqueeze(-1), points, torch.nan)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        for key in self.in_keys:
            value = self._input(next_tensordict, key)
            if value is None:
                continue
            next_tensordict.set(key, self._apply_transform(value))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        return observation_spec  # same shape and dtype

    def __repr__(self) -> str:
        return f"{type(self).__name__}(low={self.low}, high={self.high})"
