"""Farthest point sampling to exactly N points, padding by repetition (never zeros)."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded

from lift3d_rl import geometry, keys
from lift3d_rl.envs.transforms._base import ObservationStepTransform

__all__ = ["FarthestPointSample", "fps_indices", "FPS_METHODS"]

_BUCKET_HEIGHT = 5
FPS_METHODS: tuple[str, ...] = ("bucket", "exact", "torch")
"""``bucket``: fpsample's QuickFPS (KD-tree buckets; the exact FPS sequence, fast);
``exact``: fpsample's plain O(N * n) loop; ``torch``:
:func:`lift3d_rl.geometry.farthest_point_sample`. ``exact`` and ``torch`` start at index 0;
fpsample 1.0.2's bucket method maps ``start_idx`` through its KD ordering, so it starts at
another (deterministic) point and then gives exactly the FPS sequence from there. Clouds of
fewer than 32 points (the bucket method's minimum) use ``exact``."""


def fps_indices(points: np.ndarray | torch.Tensor, num_samples: int, method: str = "bucket") -> Any:
    """Indices of ``num_samples`` farthest points of one cloud, deterministic.

    Args:
        points: ``(M, 3)`` finite points, ``M >= num_samples``.
        num_samples: how many points to pick.
        method: one of :data:`FPS_METHODS`; the fpsample methods need a numpy float array.

    Returns:
        ``(num_samples,)`` int64 indices (numpy for fpsample methods, torch for ``torch``).

    Raises:
        ValueError: unknown method, or ``num_samples`` not in ``[1, M]``.
    """
    if method not in FPS_METHODS:
        raise ValueError(f"unknown FPS method {method!r}; expected one of {list(FPS_METHODS)}")
    n = int(points.shape[0])
    if not 0 < num_samples <= n:
        raise ValueError(f"cannot pick {num_samples} of {n} points by FPS (need 1..{n})")
    # float32 squared distances overflow beyond ~1e18 m (fpsample computes in float32 even
    # for float64 input). FPS is scale-invariant, so huge (broken, but finite) coordinates
    # are scaled by a power of two (exact) into [-1, 1] and still get the true sequence.
    if method == "torch":
        pts = torch.as_tensor(points)
        top = float(pts.abs().amax())
        if top > geometry.FPS_FLOAT32_LIMIT:
            pts = pts * 2.0 ** -math.ceil(math.log2(top))
        return geometry.farthest_point_sample(pts.unsqueeze(0), num_samples, start=0)[0]
    import fpsample

    pts_np = np.ascontiguousarray(points, dtype=np.float32)
    top = float(np.abs(pts_np).max())
    if top > geometry.FPS_FLOAT32_LIMIT:
        pts_np = pts_np * np.float32(2.0 ** -math.ceil(math.log2(top)))
    if method == "bucket" and n >= 2**_BUCKET_HEIGHT:
        # h = 5 (32-point buckets) is fpsample's recommendation for a few thousand points;
        # it needs at least 2**h points, smaller clouds take the exact loop (just as fast).
        idx = fpsample.bucket_fps_kdline_sampling(pts_np, num_samples, h=_BUCKET_HEIGHT,
                                                  start_idx=0)
    else:
        idx = fpsample.fps_sampling(pts_np, num_samples, start_idx=0)
    return np.asarray(idx, dtype=np.int64)


class FarthestPointSample(ObservationStepTransform):
    """Keep exactly ``num_points`` of a cloud by farthest point sampling.

    Rows with a NaN or infinite coordinate (no point, cropped) are dropped first. With at least
    ``num_points`` survivors, real FPS picks them (deterministic: a fixed start, see
    :data:`FPS_METHODS`). With fewer, every survivor is kept and the rest is filled by cycling
    through them again (copies of real points, never zeros), and a warning is issued once
    per transform. ``num_valid_points`` receives the survivor count before padding. Keys in
    ``companion_keys`` (e.g. ``point_rgb``) are gathered with the same indices.

    Unbatched inputs (inside an env worker) run on numpy with fpsample; batched inputs
    (replay-buffer samples, outside a batched env) or ``method="torch"`` use the pure-torch
    FPS of :mod:`lift3d_rl.geometry`, on the tensors' device.

    Args:
        num_points: ``N``, points per output cloud.
        in_key: cloud key, ``(..., M, 3)``.
        companion_keys: keys ``(..., M, C)`` to gather alongside (missing ones are skipped).
        num_valid_key: output key of the survivor count ``(..., 1)`` int64, or None.
        method: one of :data:`FPS_METHODS` for unbatched inputs.

    Raises:
        ValueError: on a cloud without any valid point (nothing to repeat).

    Examples:
        >>> t = FarthestPointSample(2)
        >>> td = TensorDict({"point_cloud": torch.tensor([[0.0, 0, 0], [1, 0, 0], [0.1, 0, 0]])})
        >>> t(td)["point_cloud"]
        tensor([[0., 0., 0.],
                [1., 0., 0.]])
    """

    def __init__(
        self,
        num_points: int,
        *,
        in_key: str = keys.POINT_CLOUD,
        companion_keys: Sequence[str] = (keys.POINT_RGB,),
        num_valid_key: str | None = keys.NUM_VALID_POINTS,
        method: str = "bucket",
    ) -> None:
        if num_points <= 0:
            raise ValueError(f"num_points must be positive; got {num_points}")
        if method not in FPS_METHODS:
            raise ValueError(f"unknown FPS method {method!r}; expected one of {list(FPS_METHODS)}")
        out_keys = [in_key, *companion_keys] + ([num_valid_key] if num_valid_key else [])
        super().__init__(in_keys=[in_key, *companion_keys], out_keys=out_keys)
        self.num_points = int(num_points)
        self.in_key = in_key
        self.companion_keys = list(companion_keys)
        self.num_valid_key = num_valid_key
        self.method = method
        self._warned = False

    # -- index selection ----------------------------------------------------------------
    def _select(self, points: Any, is_numpy: bool) -> tuple[Any, int]:
        """``(num_points,)`` indices into one ``(M, 3)`` cloud and its valid count."""
        # A row is valid when all its coordinates are finite; the row sum (one BLAS
        # mat-vec, much cheaper than a reduction over a length-3 axis) is finite iff so.
        # Weights of 1/4 keep the sum of three finite float32 values from overflowing.
        valid: Any
        if is_numpy:
            valid = np.flatnonzero(np.isfinite(points @ np.full(3, 0.25, dtype=points.dtype)))
        else:
            valid = torch.nonzero(torch.isfinite(points).all(-1)).squeeze(-1)
        count = int(valid.shape[0])
        if count == 0:
            raise ValueError(
                "no valid point left in the cloud (all NaN): the crop box misses the scene or "
                "the camera sees nothing; widen EnvConfig.crop_low/crop_high or check the camera"
            )
        if count >= self.num_points:
            method = self.method if is_numpy else "torch"
            return valid[fps_indices(points[valid], self.num_points, method)], count
        if not self._warned:
            warnings.warn(
                f"only {count} points survived the crop (< {self.num_points}); padding by "
                "repeating real points. Use a larger image_size, another camera or a wider "
                "crop box to avoid it (num_valid_points records the count).",
                RuntimeWarning,
                stacklevel=4,
            )
            self._warned = True
        ar = np.arange(self.num_points) % count
        return valid[ar if is_numpy else torch.as_tensor(ar, device=points.device)], count

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        cloud = self._input(next_tensordict, self.in_key)
        if cloud is None:
            return next_tensordict
        if cloud.shape[-1] != 3 or cloud.dim() < 2:
            raise ValueError(
                f"{self.in_key!r} must have shape (..., M, 3); got {tuple(cloud.shape)}"
            )
        if cloud.shape[-2] == 0:
            raise ValueError(
                f"{self.in_key!r} has no points (shape {tuple(cloud.shape)}): the camera "
                "produced an empty cloud; check the image size and the depth render"
            )
        companions = {
            k: v for k in self.companion_keys if (v := next_tensordict.get(k, None)) is not None
        }
        if cloud.dim() == 2 and cloud.device.type == "cpu" and self.method != "torch":
            idx_np, count = self._select(cloud.numpy(), is_numpy=True)
            idx = torch.from_numpy(idx_np)
            counts = torch.tensor([count], dtype=torch.int64)
        else:
            lead = cloud.shape[:-2]
            flat = cloud.reshape(-1, *cloud.shape[-2:])
            picked = [self._select(c, is_numpy=False) for c in flat]
            idx = torch.stack([p[0] for p in picked]).reshape(*lead, self.num_points)
            counts = torch.tensor([p[1] for p in picked], dtype=torch.int64).reshape(*lead, 1)
        next_tensordict.set(self.in_key, _take(cloud, idx))
        for key, value in companions.items():
            next_tensordict.set(key, _take(value, idx.to(value.device)))
        if self.num_valid_key is not None:
            next_tensordict.set(self.num_valid_key, counts.to(cloud.device))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for key in (self.in_key, *self.companion_keys):
            if key not in observation_spec.keys(True, True):
                continue
            spec = observation_spec[key]
            *batch, _, channels = spec.shape
            observation_spec[key] = Unbounded(
                (*batch, self.num_points, channels), dtype=spec.dtype, device=spec.device
            )
        if self.num_valid_key is not None:
            spec = observation_spec[self.in_key]
            observation_spec[self.num_valid_key] = Unbounded(
                (*spec.shape[:-2], 1), dtype=torch.int64, device=spec.device
            )
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_points={self.num_points}, method={self.method!r})"


def _take(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather rows ``idx`` ``(..., N)`` of ``values`` ``(..., M, C)`` -> ``(..., N, C)``."""
    if values.dim() == 2:
        return values[idx]
    lead = values.shape[:-2]
    flat_v = values.reshape(-1, *values.shape[-2:])
    flat_i = idx.reshape(flat_v.shape[0], -1)
    return geometry.gather(flat_v, flat_i).reshape(*lead, flat_i.shape[-1], values.shape[-1])
