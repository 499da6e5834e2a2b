"""Pinhole camera models read from MuJoCo, and the per-pixel rays used for back-projection.

Conventions (MuJoCo's): a camera looks along its local ``-z`` axis with ``+y`` up; the
columns of ``data.cam_xmat`` are the camera axes in world coordinates. Intrinsics come
from the vertical field of view ``model.cam_fovy`` (square pixels, principal point at the
image centre, pixel ``(u, v)`` sampled at its centre ``(u + 0.5, v + 0.5)``).

Images are stored **upright**: when a camera's up axis points below the horizon (MetaWorld's
``corner`` cameras are mounted upside down), the rendered frame is rotated by 180 degrees.
A 180-degree image rotation is the same as rolling the camera about its optical axis, so
:meth:`PinholeCamera.rays_world` simply uses the rolled rotation ``R @ diag(-1, -1, 1)``.
The decision is a pure function of the camera pose (:func:`is_upside_down`), so the render
transform and the back-projection transform always agree without sharing state.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "CAMERAS",
    "PinholeCamera",
    "camera_id",
    "camera_from_mujoco",
    "focal_length",
    "is_upside_down",
    "pixel_rays",
    "update_positions",
]

CAMERAS: tuple[str, ...] = (
    "corner",
    "corner2",
    "corner3",
    "corner4",
    "topview",
    "behindGripper",
    "gripperPOV",
)
"""Named cameras of MetaWorld's Sawyer scene (``xyz_base.xml``); Lift3D uses corner/corner2."""

_ROLL_180 = np.diag([-1.0, -1.0, 1.0]).astype(np.float32)


def focal_length(fovy_deg: float, height: int) -> float:
    """Focal length in pixels for a vertical field of view: ``f = (H / 2) / tan(fovy / 2)``."""
    return (height / 2.0) / float(np.tan(np.deg2rad(fovy_deg) / 2.0))


@functools.lru_cache(maxsize=32)
def pixel_rays(fovy_deg: float, height: int, width: int) -> np.ndarray:
    """Camera-frame ray of every pixel, scaled so that its ``z`` component is ``-1``.

    A pixel with metric z-depth ``d`` back-projects to ``d * ray`` in the camera frame.

    Args:
        fovy_deg: vertical field of view in degrees.
        height: image height ``H`` in pixels.
        width: image width ``W`` in pixels.

    Returns:
        ``(H * W, 3)`` float32, row-major over ``(v, u)``; read-only (cached).
    """
    f = focal_length(fovy_deg, height)
    u = (np.arange(width, dtype=np.float64) + 0.5 - width / 2.0) / f
    v = (np.arange(height, dtype=np.float64) + 0.5 - height / 2.0) / f
    uu, vv = np.meshgrid(u, v)
    rays = np.stack([uu, -vv, -np.ones_like(uu)], axis=-1).reshape(-1, 3).astype(np.float32)
    rays.setflags(write=False)
    return rays


def is_upside_down(rotation: np.ndarray) -> bool:
    """Whether the camera's up axis (second column of ``rotation``) points below the horizon."""
    return bool(np.asarray(rotation)[2, 1] < 0.0)


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera with its world pose, enough to back-project an upright depth image.

    Args:
        fovy: vertical field of view in degrees.
        height: image height in pixels.
        width: image width in pixels.
        position: ``(3,)`` camera centre in the world frame (metres).
        rotation: ``(3, 3)`` camera-to-world rotation (columns = camera axes in the world),
            as MuJoCo's ``data.cam_xmat``; *not* adjusted for the upright rotation.
        far: the renderer's far-plane distance in metres (background pixels come back
            near it); ``inf`` when unknown.
    """

    fovy: float
    height: int
    width: int
    position: tuple[float, float, float]
    rotation: tuple[tuple[float, float, float], ...]
    far: float = float("inf")

    @classmethod
    def from_arrays(
        cls,
        fovy: float,
        height: int,
        width: int,
        position: Sequence[float],
        rotation: Any,
        far: float = float("inf"),
    ) -> PinholeCamera:
        """Build from array-likes (``rotation`` may be ``(9,)`` or ``(3, 3)``)."""
        rot = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
        pos = np.asarray(position, dtype=np.float64).reshape(3)
        return cls(
            float(fovy),
            int(height),
            int(width),
            (float(pos[0]), float(pos[1]), float(pos[2])),
            tuple((float(r[0]), float(r[1]), float(r[2])) for r in rot),
            float(far),
        )

    @property
    def upside_down(self) -> bool:
        """Whether stored images are the renderer's frame rotated by 180 degrees."""
        return is_upside_down(np.asarray(self.rotation))

    @property
    def focal(self) -> float:
        """Focal length in pixels."""
        return focal_length(self.fovy, self.height)

    def effective_rotation(self) -> np.ndarray:
        """``(3, 3)`` float32 rotation that maps upright-image camera rays to the world."""
        rot = np.asarray(self.rotation, dtype=np.float32)
        return rot @ _ROLL_180 if self.upside_down else rot

    def rays_world(self) -> np.ndarray:
        """``(3, H * W)`` float32 world-frame ray of every pixel of the upright image.

        Rows are the x, y and z components (structure of arrays, for fast masks);
        a pixel with z-depth ``d`` lies at ``position + d * ray``.
        """
        return _rays_world(self.fovy, self.height, self.width, self.effective_rotation().tobytes())


@functools.lru_cache(maxsize=8)
def _rays_world(fovy: float, height: int, width: int, rot_bytes: bytes) -> np.ndarray:
    rot = np.frombuffer(rot_bytes, dtype=np.float32).reshape(3, 3)
    out = np.ascontiguousarray((pixel_rays(fovy, height, width) @ rot.T).T)
    out.setflags(write=False)
    return out


def camera_id(model: Any, name: str) -> int:
    """Id of the camera ``name`` in a ``mujoco.MjModel``.

    Raises:
        ValueError: unknown camera; the message lists the model's camera names.
    """
    import mujoco

    cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cid < 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        raise ValueError(f"unknown camera {name!r}; expected one of {names}")
    return int(cid)


def camera_from_mujoco(model: Any, data: Any, name: str, height: int, width: int) -> PinholeCamera:
    """The camera ``name`` at its current pose (read after ``mj_forward``/``mj_step``).

    Args:
        model: ``mujoco.MjModel``.
        data: ``mujoco.MjData`` of the same model.
        name: camera name (see :data:`CAMERAS` for MetaWorld).
        height: image height in pixels.
        width: image width in pixels.
    """
    cid = camera_id(model, name)
    far = float(model.vis.map.zfar * model.stat.extent)
    return PinholeCamera.from_arrays(
        model.cam_fovy[cid], height, width, data.cam_xpos[cid], data.cam_xmat[cid], far
    )


def update_positions(model: Any, data: Any) -> None:
    """Recompute what a render reads (body, geom and site poses, centres of mass, cameras,
    lights) from ``qpos`` and the model, after the model was edited (a moved body or
    camera). Velocities, forces and the solver's warm start are left alone, so the
    trajectory that follows is bit-identical (a full ``mj_forward`` perturbs it at
    round-off level, ~1e-16)."""
    import mujoco

    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_camlight(model, data)
