"""Every lift3d_rl name the plugin's model and processor code uses, imported in one place.

(The light config module imports ``lift3d_rl.config``'s dataclasses itself.) When
lift3d_rl moves a module, this is the file to change.
"""

from __future__ import annotations

from lift3d_rl import keys
from lift3d_rl.config import EnvConfig
from lift3d_rl.data.calibration import Calibration, CameraCalibration
from lift3d_rl.data.recordings import CloudBuilder
from lift3d_rl.models.policy import make_policy

__all__ = ["Calibration", "CameraCalibration", "CloudBuilder", "EnvConfig", "keys",
           "make_policy"]
