"""MuJoCo's cameras: find one by name, read it as a :class:`~lift3d_rl.cameras.PinholeCamera`.

The camera model itself (conventions, rays, the upright-image rule of upside-down cameras,
back-projection) lives in :mod:`lift3d_rl.cameras.pinhole`; here is what needs a
``mujoco.MjModel``: a camera's id, its pose after a step (``data.cam_xmat`` columns are the
camera axes in world coordinates, ``model.cam_fovy`` the vertical field of view) and the
positions a render reads after the model was edited.
"""

from __future__ import annotations

from typing import Any

from lift3d_rl.cameras.pinhole import PinholeCamera

__all__ = [
    "CAMERAS",
    "camera_from_mujoco",
    "camera_id",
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
