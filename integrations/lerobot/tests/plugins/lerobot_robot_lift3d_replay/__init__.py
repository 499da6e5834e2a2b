"""A ``lerobot_robot_*`` test plugin: a robot that replays recorded frames.

``get_observation`` returns the next frame of a LeRobot dataset as a robot would (joint
positions ``joint_<i>.pos`` and a raw ``(H, W, 1)`` uint16 millimetre depth frame
``<camera>_depth``); ``send_action`` logs the joint targets it receives, with the index of
the frame they answer, to ``log_path``. Only the tests put it on the path.
"""

from __future__ import annotations

import json
from functools import cached_property
from typing import Any

import numpy as np
from lerobot.robots.robot import Robot

from .config_lift3d_replay import Lift3DReplayConfig

ACTION_NAMES = ["x", "y", "z", "roll", "pitch", "yaw", "gripper"]


class Lift3DReplay(Robot):
    config_class = Lift3DReplayConfig
    name = "lift3d_replay"

    def __init__(self, config: Lift3DReplayConfig) -> None:
        super().__init__(config)
        self.config = config
        self._connected = False
        self._frame = -1

    @cached_property
    def _frames(self) -> list[dict[str, Any]]:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        ds = LeRobotDataset("replay/" + self.config.camera, root=self.config.dataset_root)
        key = f"observation.images.{self.config.camera}_depth"
        return [{"state": ds[i]["observation.state"].numpy(),
                 "depth": ds[i][key][0].numpy().round().astype(np.uint16)[..., None]}
                for i in range(len(ds))]

    @property
    def observation_features(self) -> dict:
        h, w = self._frames[0]["depth"].shape[:2]
        feats: dict[str, Any] = {f"joint_{i}.pos": float for i in range(7)}
        feats[f"{self.config.camera}_depth"] = (h, w, 1)
        return feats

    @property
    def action_features(self) -> dict:
        return {f"{n}.pos": float for n in ACTION_NAMES}

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self, calibrate: bool = True) -> None:
        self._connected = True

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def get_observation(self) -> dict[str, Any]:
        self._frame = min(self._frame + 1, len(self._frames) - 1)
        f = self._frames[self._frame]
        obs: dict[str, Any] = {f"joint_{i}.pos": float(v) for i, v in enumerate(f["state"])}
        obs[f"{self.config.camera}_depth"] = f["depth"].copy()
        return obs

    def send_action(self, action: dict[str, Any]) -> dict[str, Any]:
        with open(self.config.log_path, "a") as fh:
            fh.write(json.dumps({"frame": self._frame,
                                 "action": {k: float(v) for k, v in action.items()}}) + "\n")
        return action

    def disconnect(self) -> None:
        self._connected = False
