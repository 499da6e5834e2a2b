"""Write the golden LeRobot datasets of tests/golden/lerobot/ with the real LeRobot writer.

Run with the Python of the LeRobot venv (``scripts/lerobot_venv.sh`` builds it)::

    "$(scripts/lerobot_venv.sh --print-python)" scripts/make_lerobot_golden.py [OUT_DIR]

It records a synthetic scene whose geometry is known exactly -- the table plane ``z = 0``
and a box standing on it, seen by one pinhole camera at a known oblique pose -- through
LeRobot's own recording API (``LeRobotDataset.create`` / ``add_frame`` / ``save_episode``
/ ``finalize``), once per depth encoding LeRobot offers:

* ``depth_mm_image``: uint16 millimetre frames stored as images (LeRobot writes TIFF);
* ``depth_m_image``: float32 metre frames stored as images;
* ``depth_log_video``: uint16 millimetre frames as LeRobot's default depth video
  (12-bit log-quantised codes, HEVC ``gray12le``, x265 lossless);
* ``depth_linear_video``: float32 metre frames as a linear 12-bit depth video
  (``DepthEncoderConfig(use_log=False, depth_max=2.0)``).

Each dataset has RGB (a colour per surface), a 7-D state and a 7-D action (known
functions of the episode and frame), two episodes with different task texts, and a
block of pixels without a reading (depth 0). ``scene.json`` beside them holds the
geometry, the camera calibration and the formulas, so tests can check imported clouds
against the truth. The script depends on numpy and lerobot only (not on lift3d_rl).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

HEIGHT, WIDTH, FOCAL = 48, 64, 52.0
EYE = (0.45, -0.35, 0.55)       # camera position (metres, world = robot base, z up)
TARGET = (0.0, 0.0, 0.05)       # the point it looks at: an oblique view, not straight down
BOX_LOW = (-0.08, -0.06, 0.0)   # the box at offset 0; it slides along +x by BOX_STEP per frame
BOX_HIGH = (0.08, 0.06, 0.15)
BOX_STEP = 0.01
EPISODES = ({"length": 5, "box_start": 0.0, "task": "push the box"},
            {"length": 4, "box_start": -0.05, "task": "pull the box back"})
NO_READING = (slice(0, 4), slice(0, 6))  # rows, columns of a block recorded as depth 0
FPS = 10
COLOURS = {"table": (200, 180, 140), "box": (40, 90, 220), "none": (0, 0, 0)}


def look_at(eye, target) -> np.ndarray:
    """4x4 camera-to-world pose in OpenCV axes (+z forward, +y down, x right)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, z], axis=1)
    pose[:3, 3] = eye
    return pose


POSE = look_at(EYE, TARGET)
CX, CY = (WIDTH - 1) / 2, (HEIGHT - 1) / 2


def render(box_x: float) -> tuple[np.ndarray, np.ndarray]:
    """``(H, W)`` float64 z-depth in metres (0 = no reading) and ``(H, W, 3)`` uint8 RGB."""
    u, v = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    rays = np.stack([(u - CX) / FOCAL, (v - CY) / FOCAL, np.ones(u.shape)], -1)
    d = rays @ POSE[:3, :3].T   # world direction per metre of z-depth
    eye = POSE[:3, 3]
    t_table = np.where(d[..., 2] < 0, -eye[2] / np.minimum(d[..., 2], -1e-12), np.inf)
    low = np.array(BOX_LOW) + [box_x, 0, 0]
    high = np.array(BOX_HIGH) + [box_x, 0, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (low - eye) / d, (high - eye) / d
    enter = np.nanmax(np.minimum(t1, t2), -1)
    leave = np.nanmin(np.maximum(t1, t2), -1)
    t_box = np.where((enter <= leave) & (enter > 0), enter, np.inf)
    depth = np.minimum(t_table, t_box)
    if not np.isfinite(depth).all():
        raise SystemExit("the camera sees past the table: change EYE/TARGET")
    rgb = np.where((t_box <= t_table)[..., None], COLOURS["box"], COLOURS["table"])
    depth[NO_READING] = 0.0
    rgb[NO_READING] = COLOURS["none"]
    return depth, rgb.astype(np.uint8)


def state_action(e: int, t: int) -> tuple[np.ndarray, np.ndarray]:
    """Known 7-D state and action of frame ``t`` of episode ``e`` (float32)."""
    k = np.arange(7)
    state = (0.1 * e + 0.01 * t + 0.001 * k).astype(np.float32)
    action = (-0.2 * e + 0.03 * t - 0.002 * k).astype(np.float32)
    return state, action


LAYOUTS = {
    "depth_mm_image": {"video": False, "depth_dtype": "uint16", "encoder": None},
    "depth_m_image": {"video": False, "depth_dtype": "float32", "encoder": None},
    "depth_log_video": {"video": True, "depth_dtype": "uint16", "encoder": {}},
    "depth_linear_video": {"video": True, "depth_dtype": "float32",
                           "encoder": {"use_log": False, "depth_min": 0.01, "depth_max": 2.0}},
}


def write_dataset(out: Path, name: str, spec: dict) -> None:
    from lerobot.configs.video import DepthEncoderConfig, RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    kind = "video" if spec["video"] else "image"
    features = {
        "observation.images.front": {"dtype": kind, "shape": (HEIGHT, WIDTH, 3),
                                     "names": ["height", "width", "channels"],
                                     "info": {"is_depth_map": False}},
        "observation.images.front_depth": {"dtype": kind, "shape": (HEIGHT, WIDTH, 1),
                                           "names": ["height", "width", "channels"],
                                           "info": {"is_depth_map": True}},
        "observation.state": {"dtype": "float32", "shape": (7,),
                              "names": [f"joint_{i}" for i in range(7)]},
        "action": {"dtype": "float32", "shape": (7,),
                   "names": ["x", "y", "z", "roll", "pitch", "yaw", "gripper"]},
    }
    kwargs = {}
    if spec["video"]:
        kwargs["depth_encoder"] = DepthEncoderConfig(**spec["encoder"])
        # lossless-ish RGB so colours survive (the default AV1 at crf 30 smears 64x48 frames)
        kwargs["rgb_encoder"] = RGBEncoderConfig(vcodec="h264", pix_fmt="yuv444p", crf=0)
    root = out / name
    if root.exists():
        shutil.rmtree(root)
    ds = LeRobotDataset.create(repo_id=f"lift3d_rl/golden_{name}", fps=FPS, features=features,
                               root=root, robot_type="synthetic", use_videos=spec["video"],
                               **kwargs)
    for e, ep in enumerate(EPISODES):
        for t in range(ep["length"]):
            depth, rgb = render(ep["box_start"] + BOX_STEP * t)
            if spec["depth_dtype"] == "uint16":
                frame_depth = np.rint(depth * 1000).astype(np.uint16)
            else:
                frame_depth = depth.astype(np.float32)
            state, action = state_action(e, t)
            ds.add_frame({"observation.images.front": rgb,
                          "observation.images.front_depth": frame_depth[..., None],
                          "observation.state": state, "action": action, "task": ep["task"]})
        ds.save_episode()
    ds.finalize()


def scene() -> dict:
    import lerobot

    return {
        "lerobot_version": lerobot.__version__,
        "fps": FPS,
        "image_size": [HEIGHT, WIDTH],
        "camera": {"name": "front", "key": "observation.images.front_depth",
                   "rgb_key": "observation.images.front",
                   "intrinsics": {"fx": FOCAL, "fy": FOCAL, "cx": CX, "cy": CY},
                   "convention": "opencv", "camera_to_world": POSE.tolist(),
                   "depth": "z-depth along the camera's +z axis"},
        "table": {"plane": "z = 0"},
        "box": {"low": list(BOX_LOW), "high": list(BOX_HIGH),
                "x_offset": "box_start + box_step * frame_index", "box_step": BOX_STEP},
        "episodes": [dict(ep) for ep in EPISODES],
        "no_reading": {"rows": [NO_READING[0].start, NO_READING[0].stop],
                       "cols": [NO_READING[1].start, NO_READING[1].stop]},
        "state": "0.1 * episode + 0.01 * frame + 0.001 * k, k = 0..6 (float32)",
        "action": "-0.2 * episode + 0.03 * frame - 0.002 * k, k = 0..6 (float32)",
        "colours": COLOURS,
        "datasets": {name: {"depth_dtype": spec["depth_dtype"], "video": spec["video"],
                            "encoder": spec["encoder"]} for name, spec in LAYOUTS.items()},
    }


def main(argv: list[str]) -> None:
    out = Path(argv[0]) if argv else Path(__file__).resolve().parents[1] / "tests/golden/lerobot"
    out.mkdir(parents=True, exist_ok=True)
    for name, spec in LAYOUTS.items():
        write_dataset(out, name, spec)
        print(f"wrote {out / name}")
    (out / "scene.json").write_text(json.dumps(scene(), indent=2) + "\n")
    print(f"wrote {out / 'scene.json'}")


if __name__ == "__main__":
    main(sys.argv[1:])
