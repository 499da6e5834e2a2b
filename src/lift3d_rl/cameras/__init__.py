"""Cameras: the pinhole model, one camera's calibration, a rig of several, their files.

The one camera model of the library, below the simulator (:mod:`lift3d_rl.envs`), the
datasets (:mod:`lift3d_rl.data`) and deployment (:mod:`lift3d_rl.deploy`), which all
import it from here:

* :mod:`~lift3d_rl.cameras.pinhole`: :class:`PinholeCamera` (a simulator camera),
  :class:`CalibratedCamera` (measured intrinsics) and :func:`backproject` (depth -> world
  points, one code path for both);
* :mod:`~lift3d_rl.cameras.conventions`: the camera-axis conventions (OpenCV, OpenGL) and
  the flip between them;
* :mod:`~lift3d_rl.cameras.calibration`: :class:`CameraCalibration`, one camera as a user
  calibrates it (intrinsics, pose, depth units);
* :mod:`~lift3d_rl.cameras.rig`: :class:`CameraRig`, the cameras of one scene and the frame
  of their fused clouds (a dataset's ``calibration.yaml``);
* :mod:`~lift3d_rl.cameras.checks` (plausibility, in words that name the fix),
  :mod:`~lift3d_rl.cameras.fields` (the one parser of a camera's mapping) and
  :mod:`~lift3d_rl.cameras.io` (the one file reader and writer).
"""

from __future__ import annotations

from lift3d_rl.cameras.calibration import CameraCalibration, as_camera
from lift3d_rl.cameras.checks import CalibrationError, check_depth_units
from lift3d_rl.cameras.conventions import CONVENTIONS, FRAMES
from lift3d_rl.cameras.pinhole import CalibratedCamera, PinholeCamera, backproject
from lift3d_rl.cameras.rig import CameraRig

__all__ = [
    "CONVENTIONS",
    "FRAMES",
    "CalibratedCamera",
    "CalibrationError",
    "CameraCalibration",
    "CameraRig",
    "PinholeCamera",
    "as_camera",
    "backproject",
    "check_depth_units",
]
