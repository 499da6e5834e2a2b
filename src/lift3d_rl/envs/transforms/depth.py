"""Metric depth (and optional RGB) from a named MuJoCo camera, rendered inside the env."""

from __future__ import annotations

import os
from typing import Any, Self

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded

from lift3d_rl import keys
from lift3d_rl.cameras.pinhole import is_upside_down
from lift3d_rl.envs.cameras import camera_id
from lift3d_rl.envs.gl import MujocoGLError, configure_mujoco_gl
from lift3d_rl.envs.transforms._base import ObservationStepTransform, find_mujoco_sim

__all__ = ["MujocoDepthRender"]


class MujocoDepthRender(ObservationStepTransform):
    """Render metric z-depth ``(H, W)`` float32 (and optionally RGB) with ``mujoco.Renderer``.

    The renderer is created lazily inside the env (i.e. inside each SerialEnv/ParallelEnv
    worker), dropped when the transform is pickled, and closed by :meth:`close` (called by
    ``TransformedEnv.close``): MuJoCo render contexts left open were seen to corrupt the
    renders of the next env in the same process.

    Images are written upright (see :mod:`lift3d_rl.envs.cameras`): frames of cameras
    mounted upside down are rotated by 180 degrees, depth and RGB alike, so they stay aligned.

    Args:
        camera: camera name in the MuJoCo model (e.g. ``"corner"``).
        height: image height in pixels.
        width: image width in pixels (default: ``height``).
        rgb: also render an RGB frame into ``rgb_key``.
        fast_rgb: switch off shadows, reflections, skybox and MSAA for the RGB frame
            (about 10x cheaper on software GL); sets ``model.vis.quality.offsamples = 0``.
        depth_key: output key of the depth map (metres along the optical axis).
        rgb_key: output key of the ``(H, W, 3)`` uint8 frame.

    Examples:
        >>> env = TransformedEnv(GymWrapper(metaworld_gym_env), MujocoDepthRender("corner", 64))
        >>> env.reset()["depth"].shape
        torch.Size([64, 64])
    """

    def __init__(
        self,
        camera: str = "corner",
        height: int = 224,
        width: int | None = None,
        *,
        rgb: bool = False,
        fast_rgb: bool = True,
        depth_key: str = keys.DEPTH,
        rgb_key: str = keys.PIXELS,
    ) -> None:
        if height <= 0 or (width is not None and width <= 0):
            raise ValueError(
                f"image size must be >= 1 pixel (env.image_size); got height={height}, "
                f"width={width}"
            )
        out_keys = [depth_key] + ([rgb_key] if rgb else [])
        super().__init__(in_keys=[], out_keys=out_keys)
        self.camera = camera
        self.height = int(height)
        self.width = int(width if width is not None else height)
        self.rgb = rgb
        self.fast_rgb = fast_rgb
        self.depth_key = depth_key
        self.rgb_key = rgb_key
        self._renderer: Any = None
        self._sim: tuple[Any, Any] | None = None
        self._cam_id = -1

    @classmethod
    def for_simulator(cls, model: Any, data: Any, camera: str, height: int,
                      width: int | None = None, **kwargs: Any) -> MujocoDepthRender:
        """A renderer of ``(model, data)`` outside any env: call :meth:`render`, then
        :meth:`close` (e.g. RGB video frames of a running env that renders depth only)."""
        render = cls(camera, height, width, **kwargs)
        render._sim = (model, data)
        return render

    # -- renderer lifecycle -------------------------------------------------------------
    def _ensure_renderer(self) -> tuple[Any, Any]:
        if self._renderer is None:
            configure_mujoco_gl()  # the GL back-end is chosen here, where it is needed
            import mujoco

            # a preset simulator (one outside any env: video frames of a kept eval env)
            model, data = self._sim if self._sim is not None else find_mujoco_sim(self)
            self._cam_id = camera_id(model, self.camera)
            vis = model.vis.global_
            vis.offwidth = max(int(vis.offwidth), self.width)
            vis.offheight = max(int(vis.offheight), self.height)
            if self.rgb and self.fast_rgb:
                model.vis.quality.offsamples = 0
            try:
                renderer = mujoco.Renderer(model, self.height, self.width)
            except Exception as err:  # noqa: BLE001  (mujoco raises FatalError/RuntimeError)
                raise MujocoGLError(
                    f"could not create a MuJoCo renderer with MUJOCO_GL="
                    f"{os.environ.get('MUJOCO_GL')!r} ({err}). Set MUJOCO_GL to a back-end that "
                    "works here (egl or osmesa), or leave it unset to let lift3d_rl probe them."
                ) from err
            if self.rgb and self.fast_rgb:
                flags = renderer.scene.flags
                for flag in (
                    mujoco.mjtRndFlag.mjRND_SHADOW,
                    mujoco.mjtRndFlag.mjRND_REFLECTION,
                    mujoco.mjtRndFlag.mjRND_SKYBOX,
                ):
                    flags[flag] = 0
            self._renderer = renderer
            self._sim = (model, data)
        assert self._sim is not None
        return self._sim

    def close(self) -> None:
        """Free the GL context (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
        self._renderer = None
        self._sim = None

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state["_renderer"] = None
        state["_sim"] = None
        return state

    def clone(self) -> Self:
        """A copy that owns no renderer (it makes its own if it is ever asked to render).

        TorchRL clones the transforms before a transform into that transform's cached
        ``parent`` env (which :class:`DepthToPointCloud` reads the camera from), and
        ``Transform.clone`` copies ``__dict__`` past :meth:`__getstate__`. A clone that
        shared the renderer closed it from its ``__del__`` when the cache was dropped:
        ``env.to(device)`` drops it, and every new collector calls it, so an env reused by
        a second collector (persistent evaluation workers) failed with "render cannot be
        called after close".
        """
        twin = super().clone()
        twin.__dict__["_renderer"] = None
        twin.__dict__["_sim"] = None
        return twin

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001  (GL teardown at interpreter exit may fail)
            pass

    # -- TorchRL hooks ------------------------------------------------------------------
    def render(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Render the current simulator state.

        Returns:
            ``(depth (H, W) float32 metres, rgb (H, W, 3) uint8 or None)``, both upright.
        """
        _, data = self._ensure_renderer()
        renderer = self._renderer
        renderer.update_scene(data, camera=self._cam_id)
        rgb = None
        if self.rgb:
            renderer.disable_depth_rendering()
            rgb = renderer.render()
        renderer.enable_depth_rendering()
        depth = renderer.render()
        if is_upside_down(data.cam_xmat[self._cam_id].reshape(3, 3)):
            depth = np.ascontiguousarray(depth[::-1, ::-1])
            if rgb is not None:
                rgb = np.ascontiguousarray(rgb[::-1, ::-1])
        return depth, rgb

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        depth, rgb = self.render()
        device = next_tensordict.device
        next_tensordict.set(self.depth_key, _to_torch(depth, device))
        if rgb is not None:
            next_tensordict.set(self.rgb_key, _to_torch(rgb, device))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch = observation_spec.shape
        device = observation_spec.device
        observation_spec[self.depth_key] = Unbounded(
            (*batch, self.height, self.width), dtype=torch.float32, device=device
        )
        if self.rgb:
            observation_spec[self.rgb_key] = Bounded(
                0, 255, (*batch, self.height, self.width, 3), dtype=torch.uint8, device=device
            )
        return observation_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(camera={self.camera!r}, size={self.height}x{self.width}, "
            f"rgb={self.rgb})"
        )


def _to_torch(array: np.ndarray, device: torch.device | None) -> torch.Tensor:
    tensor = torch.from_numpy(array)
    return tensor if device is None or device.type == "cpu" else tensor.to(device)
