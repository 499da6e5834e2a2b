"""The pinhole camera model and the back-projection of depth images to world points.

Conventions (MuJoCo's, used by every camera here): a camera looks along its local ``-z``
axis with ``+y`` up; the columns of ``rotation`` are the camera axes in world coordinates.
A :class:`PinholeCamera` has the intrinsics of a simulator camera (the vertical field of
view, square pixels, principal point at the image centre, pixel ``(u, v)`` sampled at its
centre ``(u + 0.5, v + 0.5)``); a :class:`CalibratedCamera` has measured ``fx, fy, cx, cy``
(OpenCV pixel centres). :func:`backproject` treats both alike.

Images are stored **upright**: when a camera's up axis points below the horizon (MetaWorld's
``corner`` cameras are mounted upside down), the rendered frame is rotated by 180 degrees.
A 180-degree image rotation is the same as rolling the camera about its optical axis, so
:meth:`PinholeCamera.rays_world` simply uses the rolled rotation ``R @ diag(-1, -1, 1)``.
The decision is a pure function of the camera pose (:func:`is_upside_down`), so the render
transform and the back-projection always agree without sharing state.

Examples:
    >>> cam = PinholeCamera.from_arrays(90.0, 2, 2, [0, 0, 1], np.eye(3))
    >>> backproject(np.ones((2, 2), np.float32), cam)[:, 2].tolist()
    [0.0, 0.0, 0.0, 0.0]
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "CalibratedCamera",
    "PinholeCamera",
    "backproject",
    "box_mask",
    "focal_length",
    "is_upside_down",
    "pixel_rays",
]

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



@dataclass(frozen=True)
class CalibratedCamera(PinholeCamera):
    """A pinhole camera with measured intrinsics ``fx, fy, cx, cy`` (OpenCV pixel centres).

    ``rotation`` is camera-to-world in MuJoCo/OpenGL axes, as for every
    :class:`PinholeCamera`. Images are used as recorded: unlike a simulator camera, an
    upside-down mount is not rotated upright (the calibration describes the stored image).
    """

    fx: float = 1.0
    fy: float = 1.0
    cx: float = 0.0
    cy: float = 0.0

    @property
    def upside_down(self) -> bool:
        return False

    @property
    def focal(self) -> float:
        return self.fy

    def effective_rotation(self) -> np.ndarray:
        return np.asarray(self.rotation, dtype=np.float32)

    def rays_world(self) -> np.ndarray:
        return _calibrated_rays(self.height, self.width, self.fx, self.fy, self.cx, self.cy,
                                self.effective_rotation().tobytes())


@functools.lru_cache(maxsize=16)
def _calibrated_rays(height: int, width: int, fx: float, fy: float, cx: float, cy: float,
                     rot_bytes: bytes) -> np.ndarray:
    """``(3, H * W)`` world rays with camera-frame z component -1 (OpenGL axes).

    For MuJoCo intrinsics (``fx = fy = f``, ``cx = W / 2 - 0.5``) every step is the same
    float arithmetic as :func:`pixel_rays`, so the rays are equal bit
    for bit (what lets a deployed policy reproduce collector evaluation exactly).
    """
    u = (np.arange(width, dtype=np.float64) - cx) / fx
    v = (np.arange(height, dtype=np.float64) - cy) / fy
    uu, vv = np.meshgrid(u, v)
    rays = np.stack([uu, -vv, -np.ones_like(uu)], axis=-1).reshape(-1, 3).astype(np.float32)
    rot = np.frombuffer(rot_bytes, dtype=np.float32).reshape(3, 3)
    out = np.ascontiguousarray((rays @ rot.T).T)
    out.setflags(write=False)
    return out



def box_mask(x: Any, y: Any, z: Any, low: Sequence[float], high: Sequence[float]) -> Any:
    """Inclusive inside-the-box mask from coordinate arrays (numpy or torch, any shape).

    Taking the three coordinates separately keeps the mask cheap on structure-of-arrays
    data; NaN coordinates compare False, so they count as outside.
    """
    return (
        (x >= low[0]) & (x <= high[0]) & (y >= low[1]) & (y <= high[1])
        & (z >= low[2]) & (z <= high[2])
    )  # fmt: skip


def backproject(
    depth: np.ndarray,
    camera: PinholeCamera,
    *,
    far_fraction: float = 0.5,
    low: Sequence[float] | None = None,
    high: Sequence[float] | None = None,
    static: bool = False,
) -> np.ndarray:
    """Back-project upright metric z-depth to world-frame points.

    Each pixel becomes ``p = camera_position + depth * (R @ ray)`` with precomputed rays
    (one multiply-add per pixel and axis). Pixels whose depth is NaN, inf, ``<= 0`` or at
    least ``far_fraction * camera.far`` (background) become NaN rows, and so do points
    outside the optional box ``[low, high]``.

    Args:
        depth: ``(..., H, W)`` float metres along the optical axis, upright.
        camera: the camera that took the depth image (same ``H, W``).
        far_fraction: background threshold as a fraction of the far plane.
        low: optional ``(3,)`` crop box lower corner (world frame, metres).
        high: optional ``(3,)`` crop box upper corner.
        static: the camera keeps this pose over many calls (e.g. a world-fixed camera).
            With a box and one ``(H, W)`` image, the box is then turned once into a
            per-pixel depth range, and only the pixels in range are back-projected; the
            result is identical, several times cheaper.

    Returns:
        ``(..., H * W, 3)`` float32 points, NaN rows where there is no valid point.
    """
    if depth.shape[-2:] != (camera.height, camera.width):
        raise ValueError(
            f"depth of shape {depth.shape} does not match the camera's "
            f"{camera.height}x{camera.width} image"
        )
    lead = depth.shape[:-2]
    d = depth.reshape(*lead, -1).astype(np.float32, copy=False)
    rays = camera.rays_world()
    pos = camera.position
    far = far_fraction * camera.far
    if static and not lead and low is not None and high is not None:
        # Candidates: pixels whose depth lies in the (slightly widened) box range; the
        # exact tests below then run on those alone, with the same arithmetic as the
        # dense path, so both paths return the same points bit for bit.
        d_lo, d_hi = _box_depth_range(camera, tuple(low), tuple(high))
        sel = np.flatnonzero((d >= d_lo) & (d <= d_hi))
        ds = d[sel]
        x, y, z = coords = [pos[i] + ds * rays[i][sel] for i in range(3)]
        keep = (ds > 0) & (ds < far) & np.isfinite(ds) & box_mask(x, y, z, low, high)
        points = np.full((d.shape[0], 3), np.nan, dtype=np.float32)
        points[sel[keep]] = np.stack(coords, axis=-1)[keep]
        return points
    # NaN compares False, so NaN depth is dropped by the same test.
    valid = (d > 0) & (d < far) & np.isfinite(d)
    coords = [pos[i] + d * rays[i] for i in range(3)]
    if low is not None and high is not None:
        valid &= box_mask(coords[0], coords[1], coords[2], low, high)
    points = np.stack(coords, axis=-1)
    np.copyto(points, np.float32(np.nan), where=~valid[..., None])
    return points


@functools.lru_cache(maxsize=8)
def _box_depth_range(
    camera: PinholeCamera, low: tuple[float, ...], high: tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, the z-depth range ``[d_lo, d_hi]`` whose point lies in the box.

    Slab method per axis in float64, widened by a relative 1e-4 so that it is a superset
    of the exact float32 box test (which the caller re-applies). Returns ``(H * W,)``
    float32 arrays; an empty range has ``d_lo > d_hi``.
    """
    rays = camera.rays_world().astype(np.float64)
    pos = np.asarray(camera.position, dtype=np.float64)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (np.asarray(low, dtype=np.float64)[:, None] - pos) / rays
        t2 = (np.asarray(high, dtype=np.float64)[:, None] - pos) / rays
    # A zero ray component gives +-inf (no constraint, or an empty slab) or, with the
    # camera exactly on a face, NaN: treat that as no constraint (the exact test decides).
    enter = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf).max(axis=0)
    leave = np.nan_to_num(np.maximum(t1, t2), nan=np.inf).min(axis=0)
    d_lo = enter - 1e-4 * np.abs(enter) - 1e-6
    d_hi = leave + 1e-4 * np.abs(leave) + 1e-6
    return d_lo.astype(np.float32), d_hi.astype(np.float32)

