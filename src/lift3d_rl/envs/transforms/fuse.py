"""Fuse the per-pixel clouds of several cameras into one cloud (concatenated rows)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded

from lift3d_rl import keys
from lift3d_rl.envs.transforms._base import ObservationStepTransform

__all__ = ["ConcatPointClouds", "camera_names", "camera_label"]


def camera_names(camera: Any) -> list[str]:
    """``env.camera`` as a list: one name, or several (``[corner, corner2]``: fused)."""
    if camera is None:
        return []
    if isinstance(camera, str):
        return [camera]
    names = [str(c) for c in camera]
    if not names or len(set(names)) != len(names):
        raise ValueError(f"env.camera must be a camera name or a list of distinct names; got "
                         f"{camera!r}")
    return names


def camera_label(camera: Any) -> str:
    """``corner`` or ``corner+corner2`` (dataset names, tables, messages)."""
    return "+".join(camera_names(camera))


class ConcatPointClouds(ObservationStepTransform):
    """Concatenate ``(..., M_i, 3)`` clouds along the point axis into ``out_key``.

    The inputs are the per-pixel clouds of several calibrated cameras in the same (world)
    frame, with NaN rows where a camera has no point; :class:`FarthestPointSample` then
    samples the fused cloud. The inputs are removed.

    Args:
        in_keys: the per-camera cloud keys, in camera order.
        out_key: the fused cloud key.

    Examples:
        >>> t = ConcatPointClouds(["a", "b"])
        >>> t(TensorDict({"a": torch.zeros(2, 3), "b": torch.ones(1, 3)}))["point_cloud"].shape
        torch.Size([3, 3])
    """

    def __init__(self, in_keys: Sequence[str], out_key: str = keys.POINT_CLOUD) -> None:
        if len(in_keys) < 1:
            raise ValueError("ConcatPointClouds needs at least one input key")
        super().__init__(in_keys=list(in_keys), out_keys=[out_key])
        self.out_key = out_key

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        parts = [self._input(next_tensordict, k) for k in self.in_keys]
        if any(p is None for p in parts):
            return next_tensordict
        next_tensordict.set(self.out_key, torch.cat(parts, dim=-2))
        for k in self.in_keys:
            if k != self.out_key:
                next_tensordict.del_(k)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        specs = [observation_spec[k] for k in self.in_keys]
        *batch, _, channels = specs[0].shape
        total = sum(int(s.shape[-2]) for s in specs)
        for k in self.in_keys:
            del observation_spec[k]
        observation_spec[self.out_key] = Unbounded(
            (*batch, total, channels), dtype=specs[0].dtype, device=specs[0].device)
        return observation_spec
