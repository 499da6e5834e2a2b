"""Camera viewpoint shifts: a world-fixed camera orbited about its target.

The *target* is the point of the camera's optical axis nearest the workspace-box centre
(for MetaWorld's corner cameras, a point above the table). An offset rotates the camera
about the world ``z`` axis through the target (azimuth), then about the horizontal axis
perpendicular to the viewing direction (elevation, up positive), and moves it along the
viewing direction (distance, away positive); the camera's orientation turns with it, so
the target stays on the optical axis at the same image position.

With ``pose="true"`` the cloud is back-projected with the moved camera's real pose (what a
calibrated camera gives: the scene stays put in the world frame, only occlusions and
sampling change). With ``pose="nominal"`` it uses the unmoved pose (an uncalibrated, bumped
camera): the whole cloud is then moved by :meth:`CameraOrbit.nominal_from_true`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["CameraOrbit", "axis_rotation", "camera_target", "orbit", "set_world_pose", "world_pose"]


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix about unit ``axis`` by ``angle`` radians (Rodrigues)."""
    x, y, z = axis / np.linalg.norm(axis)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def camera_target(position: np.ndarray, rotation: np.ndarray,
                  centre: Sequence[float] | np.ndarray) -> np.ndarray:
    """The point of the optical axis (``-z`` of ``rotation``) nearest ``centre``, at least
    10 cm in front of the camera."""
    forward = -np.asarray(rotation, dtype=np.float64)[:, 2]
    s = max(float(forward @ (np.asarray(centre, dtype=np.float64) - position)), 0.1)
    return np.asarray(position, dtype=np.float64) + s * forward


@dataclasses.dataclass(frozen=True)
class CameraOrbit:
    """One viewpoint shift: ``moved position = target + k * Q (position - target)`` and
    ``moved rotation = Q @ rotation``.

    Attributes:
        target: ``(3,)`` world point the camera orbits.
        q: ``(3, 3)`` rotation of the shift.
        k: distance ratio (moved / nominal).
        offset: ``(azimuth deg, elevation deg, distance m)`` actually applied.
    """

    target: np.ndarray
    q: np.ndarray
    k: float
    offset: tuple[float, float, float]

    def apply(self, position: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The moved ``(position, rotation)`` of a camera at ``(position, rotation)``."""
        v = np.asarray(position, dtype=np.float64) - self.target
        return self.target + self.k * (self.q @ v), self.q @ np.asarray(rotation, np.float64)

    def nominal_from_true(self, points: np.ndarray, nominal_position: np.ndarray) -> np.ndarray:
        """Where world points ``(..., 3)`` seen by the moved camera land when back-projected
        with the nominal pose: ``t + Q^T (p - t) - (k - 1) (c - t)`` (``c``: nominal centre)."""
        v = np.asarray(nominal_position, dtype=np.float64) - self.target
        p = np.asarray(points, dtype=np.float64) - self.target
        return self.target + p @ self.q - (self.k - 1.0) * v


def orbit(position: np.ndarray, rotation: np.ndarray, centre: Sequence[float] | np.ndarray,
          azimuth: float, elevation: float, distance: float) -> CameraOrbit:
    """The :class:`CameraOrbit` of the offsets (degrees, degrees, metres).

    Raises:
        ValueError: the camera looks straight down or up (no horizontal axis to tilt
            about), or the distance offset would put it at or behind its target.
    """
    target = camera_target(position, rotation, centre)
    v = np.asarray(position, dtype=np.float64) - target
    radius = float(np.linalg.norm(v))
    if radius + distance <= 0.05:
        raise ValueError(f"distance offset {distance} m puts the camera within 5 cm of its "
                         f"target ({radius:.3f} m away); use a smaller offset")
    z = np.array([0.0, 0.0, 1.0])
    q_az = axis_rotation(z, np.deg2rad(azimuth))
    v_az = q_az @ v
    axis = np.cross(v_az, z)
    if np.linalg.norm(axis) < 1e-6 * radius:
        if elevation:
            raise ValueError("the camera looks straight down/up: elevation is undefined")
        q = q_az
    else:
        # clamp so the camera stays between 1 and 89 degrees above the target's horizon
        current = np.degrees(np.arcsin(np.clip(v_az[2] / radius, -1, 1)))
        elevation = float(np.clip(current + elevation, -89.0, 89.0) - current)
        q = axis_rotation(axis, np.deg2rad(elevation)) @ q_az
    return CameraOrbit(target, q, (radius + distance) / radius,
                       (float(azimuth), float(elevation), float(distance)))


def world_pose(model: Any, cam: int) -> tuple[np.ndarray, np.ndarray]:
    """``(position, rotation)`` of a world-fixed camera, from the model alone.

    Raises:
        ValueError: a tracking camera, or one mounted on a body other than the world.
    """
    import mujoco

    fixed = int(model.cam_mode[cam]) == mujoco.mjtCamLight.mjCAMLIGHT_FIXED
    if int(model.cam_bodyid[cam]) != 0 or not fixed:
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, cam)
        raise ValueError(f"camera {name!r} moves with a body (or tracks one); viewpoint "
                         "shifts need a world-fixed camera (e.g. corner, corner2, vil_camera)")
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(model.cam_quat[cam], dtype=np.float64))
    return np.array(model.cam_pos[cam], dtype=np.float64), rot.reshape(3, 3)


def set_world_pose(model: Any, cam: int, position: np.ndarray, rotation: np.ndarray) -> None:
    """Put the world-fixed camera ``cam`` at ``(position, rotation)`` (model fields)."""
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=np.float64).reshape(-1))
    model.cam_pos[cam] = position
    model.cam_quat[cam] = quat
