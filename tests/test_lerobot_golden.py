"""Datasets written by the real LeRobot 0.6.1 (``scripts/make_lerobot_golden.py``) import right.

``tests/golden/lerobot/`` holds one recording of a known scene -- the table plane z = 0 and
a box sliding along x, seen by one camera at an oblique pose -- per depth encoding LeRobot
offers: uint16 millimetre TIFF images, float32 metre TIFF images, its default 12-bit
log-quantised HEVC depth video, and a linear 12-bit depth video. ``scene.json`` beside them
has the geometry and the calibration LeRobot does not record. The clouds imported from each
must lie on the table or the box within the encoding's precision, and depth, actions, state,
tasks and episode boundaries must be the recorded ones.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from lift3d_rl import keys
from lift3d_rl.cameras import CalibrationError, CameraCalibration, CameraRig
from lift3d_rl.data.lerobot.reader import LeRobotLayout
from lift3d_rl.data.lerobot.recordings import import_lerobot, read_lerobot_episodes
from lift3d_rl.data.recordings import ImportSettings, load_real_dataset

pytest.importorskip("pyarrow")

GOLDEN = Path(__file__).resolve().parent / "golden" / "lerobot"
SCENE = json.loads((GOLDEN / "scene.json").read_text())
NAMES = sorted(SCENE["datasets"])
DEPTH_KEY = SCENE["camera"]["key"]


def _generator():
    """The generating script (numpy only at import): its ray caster and formulas."""
    path = Path(__file__).resolve().parents[1] / "scripts" / "make_lerobot_golden.py"
    spec = importlib.util.spec_from_file_location("make_lerobot_golden", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GEN = _generator()


def _calibration(name: str) -> CameraRig:
    cam = SCENE["camera"]
    unit = LeRobotLayout(GOLDEN / name).depth_encoding(DEPTH_KEY).unit
    h, w = SCENE["image_size"]
    return CameraRig((CameraCalibration(
        name=cam["name"], height=h, width=w, **cam["intrinsics"],
        camera_to_world=np.array(cam["camera_to_world"]), convention=cam["convention"],
        depth_scale={"mm": 0.001, "m": 1.0}[unit], depth_range=(0.05, 3.0), key=cam["key"],
        rgb_key=cam["rgb_key"]),), source=str(GOLDEN / "scene.json"))


def _depth_tolerance(name: str, truth_m: np.ndarray) -> np.ndarray:
    """Metres a reading may be off: half a stored unit or half a 12-bit code."""
    enc = SCENE["datasets"][name]
    if not enc["video"]:
        return np.full(truth_m.shape, 0.5e-3 if enc["depth_dtype"] == "uint16" else 1e-6)
    params = {"depth_min": 0.01, "depth_max": 10.0, "shift": 3.5, "use_log": True,
              **enc["encoder"]}
    lo, hi, shift = params["depth_min"], params["depth_max"], params["shift"]
    if params["use_log"]:
        step = (truth_m + shift) * (math.log(hi + shift) - math.log(lo + shift)) / 4095
    else:
        step = np.full(truth_m.shape, (hi - lo) / 4095)
    return 0.5 * step + 0.5e-3 * (enc["depth_dtype"] == "uint16") + 1e-6


def _box_offset(episode: int, frame: int) -> float:
    return SCENE["episodes"][episode]["box_start"] + SCENE["box"]["box_step"] * frame


def _distance_to_scene(points: np.ndarray, box_x: float) -> tuple[np.ndarray, np.ndarray]:
    """Each point's distance to the table plane and to the box's surface (metres)."""
    low = np.array(SCENE["box"]["low"]) + [box_x, 0, 0]
    high = np.array(SCENE["box"]["high"]) + [box_x, 0, 0]
    outside = np.linalg.norm(np.maximum(np.maximum(low - points, points - high), 0), axis=1)
    inside = np.minimum(points - low, high - points).min(1).clip(min=0)
    return np.abs(points[:, 2]), np.where(outside > 0, outside, inside)


@pytest.mark.parametrize("name", NAMES)
def test_golden_frames_read_back_as_recorded(name):
    """Depth (zero block = no reading), RGB, 7-D state and action, tasks, episode bounds."""
    cal = _calibration(name)
    episodes = list(read_lerobot_episodes(GOLDEN / name, cal, rgb=True))
    assert [ep.index for ep in episodes] == [0, 1]
    assert [ep.length for ep in episodes] == [e["length"] for e in SCENE["episodes"]]
    assert [ep.task for ep in episodes] == [e["task"] for e in SCENE["episodes"]]
    rows, cols = (slice(*SCENE["no_reading"][k]) for k in ("rows", "cols"))
    scale = cal.cameras[0].depth_scale
    for e, ep in enumerate(episodes):
        for t in range(ep.length):
            state, action = GEN.state_action(e, t)
            np.testing.assert_array_equal(ep.action[t].astype(np.float32), action)
            np.testing.assert_array_equal(ep.state[t], state)
            truth, rgb = GEN.render(_box_offset(e, t))
            depth = ep.depth["front"][t].astype(np.float64) * scale
            assert (depth[rows, cols] == 0).all()  # LeRobot's code 0 is no reading
            seen = truth > 0
            err = np.abs(depth[seen] - truth[seen])
            assert (err <= _depth_tolerance(name, truth[seen])).all(), err.max()
            colour_err = np.abs(ep.rgb["front"][t].astype(int) - rgb).mean()
            assert colour_err < (2.0 if SCENE["datasets"][name]["video"] else 1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_golden_clouds_lie_on_the_known_surfaces(tmp_path, name):
    settings = ImportSettings(num_points=256, crop_low=[-1.0, -1.0, -0.05],
                              crop_high=[1.0, 1.0, 0.5], normalization="none",
                              val_episodes=0, store_depth=True)
    out = import_lerobot(GOLDEN / name, tmp_path / "out", settings,
                         calibration=_calibration(name), state_key="observation.state")
    ds = load_real_dataset(out)
    steps = ds.train
    assert steps.batch_size[0] == sum(e["length"] for e in SCENE["episodes"])
    tol = 1.5e-3 if SCENE["datasets"][name]["video"] else 0.6e-3
    for i in range(steps.batch_size[0]):
        e, t = int(steps.get(keys.EPISODE)[i]), int(steps.get(keys.STEP)[i])
        pts = steps.get(keys.POINT_CLOUD)[i].numpy().astype(np.float64)
        table, box = _distance_to_scene(pts, _box_offset(e, t))
        nearest = np.minimum(table, box)
        assert nearest.max() <= tol, (name, e, t, nearest.max())
        # the box is in view (its top and sides), not just the table
        assert int(((box <= tol) & (pts[:, 2] > 0.01)).sum()) >= 5
    assert ds.meta["source"]["lerobot_version"] == "v3.0" and ds.meta["frame"] == "world"


def test_golden_without_calibration_says_lerobot_records_none(tmp_path):
    with pytest.raises(CalibrationError, match="LeRobot records no camera calibration"):
        import_lerobot(GOLDEN / "depth_log_video", tmp_path / "out",
                       ImportSettings(num_points=64))
    assert not (tmp_path / "out").exists()


def test_golden_depth_units_must_match_the_calibration(tmp_path):
    """Float metre frames read with a millimetre depth_scale: refused, the fix named."""
    import dataclasses

    cal = _calibration("depth_m_image")
    wrong = dataclasses.replace(cal, cameras=(dataclasses.replace(cal.cameras[0],
                                                                  depth_scale=0.001),))
    with pytest.raises(CalibrationError, match=r"depth_unit 'm'.*set depth_scale: 1.0"):
        import_lerobot(GOLDEN / "depth_m_image", tmp_path / "out",
                       ImportSettings(num_points=64), calibration=wrong)


def test_golden_files_are_small():
    total = sum(p.stat().st_size for p in GOLDEN.rglob("*") if p.is_file())
    assert total < 3_000_000, total


# --- LeRobot's own reader over our exports (scripts/check_with_lerobot.sh) ---------------

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _run_lerobot_check(tmp_path: Path, *layouts: str) -> str:
    import os
    import subprocess
    import sys

    found = subprocess.run([str(SCRIPTS / "lerobot_venv.sh"), "--print-python"],
                           capture_output=True, text=True)
    if found.returncode != 0:
        pytest.skip(f"{found.stderr.strip()} (build it: scripts/lerobot_venv.sh)")
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = {**os.environ, "PYTHON": sys.executable, "WORK_DIR": str(tmp_path),
           "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    run = subprocess.run([str(SCRIPTS / "check_with_lerobot.sh"), *layouts], env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr[-3000:]
    return run.stdout


def test_lerobot_reads_our_depth_video_and_converts_our_v21(tmp_path):
    """LeRobot 0.6.1's LeRobotDataset iterates our v3.0 depth-video export and (after its
    convert_dataset_v21_to_v30) our v2.1 export: depth, task, action, episode, fps, stats."""
    out = _run_lerobot_check(tmp_path, "v3.0_video", "v2.1_png")
    assert "2/2 layouts read back by LeRobot" in out, out


@pytest.mark.slow
def test_lerobot_reads_every_export_layout(tmp_path):
    out = _run_lerobot_check(tmp_path)
    assert "7/7 layouts read back by LeRobot" in out, out


def test_golden_stage1_frames_need_the_recorded_depth_unit(tmp_path):
    """The stage-1 frame converter reads the golden video in metres with the right
    --depth-scale, and refuses the wrong one naming the option."""
    from lift3d_rl.config import FramesConfig
    from lift3d_rl.data.frames.lerobot import convert_lerobot
    from lift3d_rl.data.storage import DatasetError

    def cfg(scale: float) -> FramesConfig:
        return FramesConfig(source="lerobot", path=str(GOLDEN / "depth_log_video"),
                            root=str(tmp_path), depth_key=DEPTH_KEY, depth_scale=scale,
                            every=1, image_size=48, val_fraction=0.0)

    with pytest.raises(DatasetError, match=r"depth_unit 'mm'.*frames.depth_scale=0.001"):
        convert_lerobot(cfg(1.0), tmp_path / "bad", progress=False)
    assert not (tmp_path / "bad").exists()
    from lift3d_rl.data.frames.store import load_frames

    out = convert_lerobot(cfg(0.001), tmp_path / "ok", progress=False)
    frames = load_frames(out, "train")
    assert sorted(frames.tasks) == sorted(e["task"] for e in SCENE["episodes"])
    depth = frames.data.get(keys.DEPTH).numpy()
    seen = depth > 0
    truth = np.stack([GEN.render(_box_offset(e, t))[0][:, 8:56]  # the centre 48 x 48
                      for e, ep in enumerate(SCENE["episodes"]) for t in range(ep["length"])])
    # metres, not codes x 0.001 (the old reader's median: 0.61 m for the true 0.79 m)
    assert abs(float(np.median(depth[seen])) - float(np.median(truth[truth > 0]))) < 2e-3
