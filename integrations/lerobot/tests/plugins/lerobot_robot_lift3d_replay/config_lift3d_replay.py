"""``--robot.type=lift3d_replay``: the test stand-in robot's config."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.robots.config import RobotConfig


@RobotConfig.register_subclass("lift3d_replay")
@dataclass
class Lift3DReplayConfig(RobotConfig):
    dataset_root: str = ""  # a LeRobot dataset with observation.state and <camera>_depth
    camera: str = "front"
    log_path: str = ""  # each sent action, one JSON line: {"frame": i, "action": {...}}
