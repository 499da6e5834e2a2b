"""Optional point normalisation (the encoders normalise by themselves by default)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite

from lift3d_rl import geometry, keys
from lift3d_rl.envs.transforms._base import ObservationStepTransform
from lift3d_rl.envs.transforms.crop import check_box

__all__ = ["NormalizePointCloud", "NORMALIZE_MODES"]

NORMALIZE_MODES: tuple[str, ...] = ("box", "unit_sphere")
"""``box``: the fixed world box ``[low, high]`` -> ``[-1, 1]^3`` (sample-independent);
``unit_sphere``: per cloud, subtract the centroid and divide by the largest radius."""


class NormalizePointCloud(ObservationStepTransform):
    """Normalise a ``(..., N, 3)`` cloud; simulator-free (env, batches, replay buffers).

    Args:
        mode: one of :data:`NORMALIZE_MODES`; default ``box`` when ``low`` and ``high``
            are given, else ``unit_sphere`` (needs no bounds, so ``NormalizePointCloud()``
            works on any cloud).
        low: ``(3,)`` box lower corner (``box`` mode only).
        high: ``(3,)`` box upper corner (``box`` mode only).
        in_key: cloud key.
        out_key: output key (default: overwrite ``in_key``).

    Examples:
        >>> t = NormalizePointCloud(low=[0, 0, 0], high=[2, 2, 2])  # mode "box"
        >>> t(TensorDict({"point_cloud": torch.ones(1, 3)}))["point_cloud"]
        tensor([[0., 0., 0.]])
        >>> NormalizePointCloud().mode
        'unit_sphere'
    """

    def __init__(
        self,
        mode: str | None = None,
        *,
        low: Sequence[float] | None = None,
        high: Sequence[float] | None = None,
        in_key: str = keys.POINT_CLOUD,
        out_key: str | None = None,
    ) -> None:
        if mode is None:
            mode = "box" if low is not None and high is not None else "unit_sphere"
        if mode not in NORMALIZE_MODES:
            raise ValueError(f"unknown mode {mode!r}; expected one of {list(NORMALIZE_MODES)}")
        box: tuple[list[float], list[float]] | None = None
        if mode == "box":
            if low is None or high is None:
                raise ValueError("mode='box' needs low and high (e.g. EnvConfig.crop_low/high)")
            box = check_box(low, high)
        elif low is not None or high is not None:
            raise ValueError(f"low/high are used by mode='box' only; got mode={mode!r}")
        super().__init__(in_keys=[in_key], out_keys=[out_key or in_key])
        self.mode = mode
        self.low: list[float] | None = box[0] if box is not None else None
        self.high: list[float] | None = box[1] if box is not None else None

    def _apply_transform(self, points: torch.Tensor) -> torch.Tensor:
        if self.low is not None and self.high is not None:  # mode "box" (__init__ checks)
            return geometry.normalize_to_box(points, self.low, self.high)
        return geometry.normalize_unit_sphere(points)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        value = self._input(next_tensordict, self.in_keys[0])
        if value is None:
            return next_tensordict
        next_tensordict.set(self.out_keys[0], self._apply_transform(value))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        src: Any = observation_spec[self.in_keys[0]]
        if self.out_keys[0] != self.in_keys[0]:
            observation_spec[self.out_keys[0]] = src.clone()
        return observation_spec
