"""TorchRL transforms of the point-cloud observation pipeline, each usable on its own.

``MujocoDepthRender -> DepthToPointCloud -> CropBox -> FarthestPointSample ->
NormalizePointCloud``; only the first (and ``DepthToPointCloud`` with a camera *name*) needs
the simulator, the others also run on batched tensors and replay-buffer samples.
"""

from __future__ import annotations

from lift3d_rl.envs.transforms.crop import CropBox
from lift3d_rl.envs.transforms.depth import MujocoDepthRender
from lift3d_rl.envs.transforms.fuse import ConcatPointClouds
from lift3d_rl.envs.transforms.history import ObservationHistory
from lift3d_rl.envs.transforms.instruction import LanguageInstruction
from lift3d_rl.envs.transforms.normalize import NORMALIZE_MODES, NormalizePointCloud
from lift3d_rl.envs.transforms.points import DepthToPointCloud
from lift3d_rl.envs.transforms.sampling import FPS_METHODS, FarthestPointSample, fps_indices
from lift3d_rl.envs.transforms.state import METAWORLD_ROBOT_STATE, RobotState

__all__ = [
    "ConcatPointClouds",
    "CropBox",
    "DepthToPointCloud",
    "FPS_METHODS",
    "FarthestPointSample",
    "LanguageInstruction",
    "METAWORLD_ROBOT_STATE",
    "MujocoDepthRender",
    "NORMALIZE_MODES",
    "NormalizePointCloud",
    "ObservationHistory",
    "RobotState",
    "fps_indices",
]
