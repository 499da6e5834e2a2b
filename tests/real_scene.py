"""A ray-cast tabletop scene seen by calibrated cameras (test helper, no simulator).

The table is the plane ``z = 0``; a box ``[-0.1, 0.1]^2 x [0, 0.2]`` stands on it. Depth
is the exact z-depth along each pixel's ray, so clouds made from it can be checked
against the geometry.
"""

from __future__ import annotations

import numpy as np

from lift3d_rl.cameras import CameraCalibration, CameraRig

BOX_LOW = np.array([-0.1, -0.1, 0.0])
BOX_HIGH = np.array([0.1, 0.1, 0.2])


def look_at(eye, target=(0.0, 0.0, 0.1)) -> np.ndarray:
    """4x4 OpenCV camera-to-world pose at ``eye`` looking at ``target`` (+z forward)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, :3] = np.stack([x, y, z], axis=1)
    m[:3, 3] = eye
    return m


def camera(name: str, eye, *, h: int = 48, w: int = 64, f: float = 56.0,
           depth_scale: float = 0.001, key: str | None = None) -> CameraCalibration:
    return CameraCalibration(name=name, height=h, width=w, fx=f, fy=f, cx=(w - 1) / 2,
                             cy=(h - 1) / 2, camera_to_world=look_at(eye),
                             depth_scale=depth_scale, depth_range=(0.05, 3.0),
                             key=key or f"observation.images.{name}_depth")


def render(cal: CameraCalibration, box_offset=(0.0, 0.0)) -> np.ndarray:
    """``(H, W)`` float32 z-depth (metres) of the scene, the box shifted by ``box_offset``."""
    u, v = np.meshgrid(np.arange(cal.width), np.arange(cal.height))
    rays_cam = np.stack([(u - cal.cx) / cal.fx, (v - cal.cy) / cal.fy, np.ones_like(u, float)],
                        -1)
    rot, eye = cal.camera_to_world[:3, :3], cal.camera_to_world[:3, 3]
    d = rays_cam @ rot.T  # world direction per unit z-depth
    t_table = np.where(d[..., 2] < 0, -eye[2] / np.where(d[..., 2] == 0, -1, d[..., 2]), np.inf)
    off = np.array([*box_offset, 0.0])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (BOX_LOW + off - eye) / d
        t2 = (BOX_HIGH + off - eye) / d
    enter = np.nanmax(np.minimum(t1, t2), -1)
    leave = np.nanmin(np.maximum(t1, t2), -1)
    t_box = np.where((enter <= leave) & (enter > 0), enter, np.inf)
    return np.minimum(t_table, t_box).astype(np.float32)


def one_camera() -> CameraRig:
    return CameraRig((camera("front", (0.0, 0.0, 1.0)),))


def two_cameras() -> CameraRig:
    return CameraRig((camera("left", (0.6, 0.05, 0.6)), camera("right", (-0.6, -0.05, 0.6))))


def on_box_face(points: np.ndarray, axis: int, value: float, tol: float) -> np.ndarray:
    """Mask of points on the box face ``coordinate[axis] == value`` (within the face)."""
    others = [i for i in range(3) if i != axis]
    inside = np.all((points[:, others] >= BOX_LOW[others] - tol)
                    & (points[:, others] <= BOX_HIGH[others] + tol), axis=1)
    return inside & (np.abs(points[:, axis] - value) <= tol)
