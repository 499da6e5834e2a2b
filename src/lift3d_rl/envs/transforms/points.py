"""Depth image -> world-frame point cloud (one row per pixel, NaN where there is no point)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded

from lift3d_rl import keys
from lift3d_rl.cameras.pinhole import PinholeCamera, backproject
from lift3d_rl.envs.cameras import camera_from_mujoco
from lift3d_rl.envs.transforms._base import ObservationStepTransform, find_mujoco_sim
from lift3d_rl.envs.transforms.crop import check_box

__all__ = ["DepthToPointCloud"]


class DepthToPointCloud(ObservationStepTransform):
    """Turn ``depth`` ``(H, W)`` into a world-frame ``point_cloud`` ``(H * W, 3)``.

    The cloud keeps one row per pixel, with NaN rows where there is no valid point (NaN,
    inf, non-positive or far-plane depth; optionally outside a crop box), so its shape is
    static; :class:`FarthestPointSample` drops the NaN rows. Intrinsics come from the
    camera's ``fovy``, extrinsics from ``MjData`` at every step (tracking cameras work).

    Args:
        camera: a camera name, read from the MuJoCo simulator under the env (inside the
            env worker only), or a fixed :class:`PinholeCamera` (works anywhere, including
            replay-buffer samples and batched tensors).
        crop_low: optional ``(3,)`` world-frame box lower corner; cropping here is the same
            as a following :class:`CropBox` but cheaper (no extra pass over the cloud).
        crop_high: optional ``(3,)`` upper corner.
        rgb_key: if given, also emit per-pixel colours from this ``(H, W, 3)`` uint8 image
            into ``point_rgb_key`` as ``(H * W, 3)`` float32 in ``[0, 1]``.
        far_fraction: depth at or beyond this fraction of the far plane is background.
        depth_key: input depth key.
        out_key: output point key.
        point_rgb_key: output colour key.

    Examples:
        >>> cam = PinholeCamera.from_arrays(45.0, 4, 4, [0, 0, 1], np.eye(3))
        >>> t = DepthToPointCloud(cam)
        >>> t(TensorDict({"depth": torch.ones(4, 4)}))["point_cloud"][..., 2].unique()
        tensor([0.])
    """

    def __init__(
        self,
        camera: str | PinholeCamera,
        *,
        crop_low: Sequence[float] | None = None,
        crop_high: Sequence[float] | None = None,
        rgb_key: str | None = None,
        far_fraction: float = 0.5,
        depth_key: str = keys.DEPTH,
        out_key: str = keys.POINT_CLOUD,
        point_rgb_key: str = keys.POINT_RGB,
    ) -> None:
        in_keys = [depth_key] + ([rgb_key] if rgb_key else [])
        out_keys = [out_key] + ([point_rgb_key] if rgb_key else [])
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        if (crop_low is None) != (crop_high is None):
            raise ValueError("give both crop_low and crop_high, or neither")
        self.crop: tuple[list[float], list[float]] | None = (
            check_box(crop_low, crop_high)
            if crop_low is not None and crop_high is not None else None
        )
        if not 0 < far_fraction <= 1:
            raise ValueError(f"far_fraction must be in (0, 1]; got {far_fraction}")
        self.camera = camera
        self.far_fraction = far_fraction
        self.depth_key = depth_key
        self.out_key = out_key
        self.rgb_key = rgb_key
        self.point_rgb_key = point_rgb_key
        self._sim: tuple[Any, Any] | None = None
        self._last_camera: PinholeCamera | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state["_sim"] = None
        return state

    def current_camera(self, height: int, width: int) -> PinholeCamera:
        """The camera model used for the next call (a fixed one, or read from the sim)."""
        if isinstance(self.camera, PinholeCamera):
            return self.camera
        if self._sim is None:
            self._sim = find_mujoco_sim(self)
        return camera_from_mujoco(*self._sim, self.camera, height, width)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        depth = self._input(next_tensordict, self.depth_key)
        if depth is None:
            return next_tensordict
        if depth.dim() > 2 and not isinstance(self.camera, PinholeCamera):
            raise ValueError(
                f"a camera given by name ({self.camera!r}) is read from one simulator, but the "
                f"depth is batched {tuple(depth.shape)}: put the transform inside each env "
                "worker, or pass a PinholeCamera"
            )
        camera = self.current_camera(depth.shape[-2], depth.shape[-1])
        low, high = self.crop if self.crop is not None else (None, None)
        # A camera with the same pose as on the previous call is taken as static (world-
        # fixed cameras); tracking cameras move every step and keep the dense path.
        static = camera == self._last_camera
        self._last_camera = camera
        points = backproject(
            depth.detach().cpu().numpy(), camera, far_fraction=self.far_fraction, low=low,
            high=high, static=static,
        )  # fmt: skip
        next_tensordict.set(self.out_key, torch.from_numpy(points).to(depth.device))
        if self.rgb_key is not None:
            rgb = next_tensordict.get(self.rgb_key)
            colours = rgb.reshape(*rgb.shape[:-3], -1, 3).to(torch.float32) / 255.0
            next_tensordict.set(self.point_rgb_key, colours)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        depth_spec = observation_spec[self.depth_key]
        *batch, height, width = depth_spec.shape
        observation_spec[self.out_key] = Unbounded(
            (*batch, height * width, 3), dtype=torch.float32, device=depth_spec.device
        )
        if self.rgb_key is not None:
            observation_spec[self.point_rgb_key] = Unbounded(
                (*batch, height * width, 3), dtype=torch.float32, device=depth_spec.device
            )
        return observation_spec

    def __repr__(self) -> str:
        cam = self.camera if isinstance(self.camera, str) else "PinholeCamera(...)"
        return f"{type(self).__name__}(camera={cam!r}, crop={self.crop})"
