"""The golden LeRobot datasets' calibration (tests/golden/lerobot/scene.json), as a file."""

from __future__ import annotations

import json
import sys
from pathlib import Path

GOLDEN = Path(__file__).resolve().parents[3] / "tests" / "golden" / "lerobot"
DEPTH_SCALE = {"depth_mm_image": 0.001, "depth_m_image": 1.0, "depth_log_video": 0.001,
               "depth_linear_video": 1.0}
# the importer settings the tests compare against (a box around the table and the box)
NUM_POINTS, CROP_LOW, CROP_HIGH = 64, [-1.0, -1.0, -0.05], [1.0, 1.0, 0.5]


def calibration_dict(name: str) -> dict:
    scene = json.loads((GOLDEN / "scene.json").read_text())
    cam = scene["camera"]
    h, w = scene["image_size"]
    entry = {"image_size": [h, w], "intrinsics": cam["intrinsics"],
             "camera_to_world": cam["camera_to_world"], "convention": cam["convention"],
             "depth_scale": DEPTH_SCALE[name], "depth_range": [0.05, 3.0], "key": cam["key"],
             "rgb_key": cam["rgb_key"]}
    return {"version": 1, "frame": "world", "cameras": {cam["name"]: entry}}


def write_calibration(name: str, path: Path) -> Path:
    path.write_text(json.dumps(calibration_dict(name), indent=2))
    return path


if __name__ == "__main__":
    print(write_calibration(sys.argv[1], Path(sys.argv[2])))
