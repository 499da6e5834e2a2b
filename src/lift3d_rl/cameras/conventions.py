"""Camera-axis conventions and cloud frames: the one table, and the flip between the axes.

* ``"opencv"``: x right, y down, z forward (RealSense, OpenCV, ROS optical frames, most
  calibration tools);
* ``"opengl"``: x right, y up, looking along -z (MuJoCo, OpenGL, Blender).

A camera-to-world rotation converts between the two by flipping the camera's y and z axes:
``R_opengl = R_opencv @ FLIP_YZ`` (and back: the flip is its own inverse). Files may name a
convention by the tool that uses it (:data:`CONVENTION_ALIASES`); code holds the canonical
name only.

Examples:
    >>> convention_name("RealSense")
    'opencv'
    >>> to_opengl(np.eye(3), "opencv").diagonal().tolist()
    [1.0, -1.0, -1.0]
"""

from __future__ import annotations

import numpy as np

__all__ = ["CONVENTIONS", "CONVENTION_ALIASES", "FLIP_YZ", "FRAMES", "convention_name",
           "to_opencv", "to_opengl"]

CONVENTIONS: tuple[str, ...] = ("opencv", "opengl")
"""Camera-axis conventions: OpenCV (+z forward, +y down) and OpenGL/MuJoCo (-z, +y up)."""
CONVENTION_ALIASES: dict[str, str] = {
    "opencv": "opencv", "ros": "opencv", "realsense": "opencv",
    "opengl": "opengl", "mujoco": "opengl", "blender": "opengl",
}
"""Names a file may give a convention (any case) -> the canonical name."""
FRAMES: tuple[str, ...] = ("world", "camera")
"""Frames of a rig's clouds. ``world``: the robot base frame via each ``camera_to_world``;
``camera``: the (first) camera's OpenCV frame, for users without extrinsics."""

FLIP_YZ = np.diag([1.0, -1.0, -1.0])
"""OpenCV <-> OpenGL camera axes (right-multiplied onto a camera-to-world rotation)."""
FLIP_YZ.setflags(write=False)


def convention_name(name: object) -> str | None:
    """The canonical convention of ``name`` (an alias, any case), or None if unknown."""
    return CONVENTION_ALIASES.get(str(name).lower())


def to_opengl(rotation: np.ndarray, convention: str) -> np.ndarray:
    """A ``(3, 3)`` camera-to-world rotation in ``convention`` axes, in OpenGL axes."""
    return rotation @ FLIP_YZ if convention == "opencv" else np.asarray(rotation)


def to_opencv(rotation: np.ndarray, convention: str) -> np.ndarray:
    """A ``(3, 3)`` camera-to-world rotation in ``convention`` axes, in OpenCV axes."""
    return np.asarray(rotation) if convention == "opencv" else rotation @ FLIP_YZ
