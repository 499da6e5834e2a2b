"""Real-recording import throughput (frames/s) against the simulator's own collection.

Collects a few MetaWorld episodes with the scripted expert (``collect_demos``, depth kept):
that is the simulator path's frames/s (step + render + back-project + crop + FPS +
storage). The same frames are then written as "real" recordings (uint16 millimetre depth,
a calibration of the same camera) and imported, side by side in one run:

* ``lerobot png``: LeRobot v2.1, 16-bit PNG depth images in the parquet tables;
* ``lerobot video``: LeRobot v3.0, LeRobot's 12-bit log-quantised HEVC depth video;
* ``zarr clouds``: a DP3 zarr buffer (format 2) with recorded per-pixel clouds (crop + FPS);

and prints each path's frames/s and its ratio to the simulator's collection.

    python benchmarks/bench_import_real.py --episodes 3 --steps 50 --image-size 128

``--memory`` measures the importers' peak memory instead: one synthetic episode of
``--frames`` frames and one ten times longer, each imported in a fresh subprocess (its
peak RSS, ``VmHWM``, minus the RSS it had before importing), for a LeRobot v2.1
recording with 16-bit PNG depth, one with FFV1 depth video, and a DP3 zarr buffer with
metric depth; it prints both peaks and their ratio (1.0: the peak does not grow with the
episode's length).

    python benchmarks/bench_import_real.py --memory --frames 30 --height 480 --width 640
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lift3d_rl.envs.gl import configure_mujoco_gl

configure_mujoco_gl()

import numpy as np  # noqa: E402

from lift3d_rl import keys  # noqa: E402
from lift3d_rl.cameras import CameraCalibration, CameraRig, backproject  # noqa: E402
from lift3d_rl.config import DataConfig, EnvConfig  # noqa: E402
from lift3d_rl.data import collect_demos, load_split  # noqa: E402
from lift3d_rl.data.lerobot.recordings import import_lerobot  # noqa: E402
from lift3d_rl.data.lerobot.writer import write_lerobot  # noqa: E402
from lift3d_rl.data.recordings import ImportSettings, RecordedEpisode  # noqa: E402
from lift3d_rl.data.recordings.actions import ActionLayout  # noqa: E402
from lift3d_rl.data.recordings.dp3_zarr import import_zarr  # noqa: E402
from lift3d_rl.envs import make_env, resolve_env_config  # noqa: E402
from lift3d_rl.envs.cameras import camera_from_mujoco  # noqa: E402
from lift3d_rl.envs.stack import gym_env_of  # noqa: E402

MEMORY_FORMATS = ("lerobot_png", "lerobot_video", "zarr_depth")


def _looking_down(height: int, width: int, depth_scale: float) -> CameraRig:
    """One camera 1 m above the table, looking straight down (OpenCV axes)."""
    pose = np.diag([1.0, -1.0, -1.0, 1.0])
    pose[2, 3] = 1.0
    f = 0.8 * width
    return CameraRig((CameraCalibration(
        name="front", height=height, width=width, fx=f, fy=f, cx=(width - 1) / 2,
        cy=(height - 1) / 2, camera_to_world=pose, depth_scale=depth_scale,
        depth_range=(0.05, 3.0), key="observation.images.front_depth"),))


def _synthetic_depth(frames: int, height: int, width: int) -> np.ndarray:
    """``(frames, H, W)`` metres: the table at 1 m, a box top at 0.8 m sliding along x."""
    depth = np.ones((frames, height, width), np.float32)
    h0, w0 = height // 3, width // 4
    for t in range(frames):
        x = (t * 3) % (width - w0)
        depth[t, h0:2 * h0, x:x + w0] = 0.8
    return depth


def _write_synthetic(path: Path, fmt: str, frames: int, height: int, width: int) -> Path:
    depth = _synthetic_depth(frames, height, width)
    action = np.zeros((frames, 4), np.float32)
    if fmt == "zarr_depth":
        import zarr

        g = zarr.open_group(str(path), mode="w", zarr_format=2)
        g.create_array("data/depth", data=depth, chunks=(8, height, width))
        g.create_array("data/action", data=action)
        g.create_array("data/state", data=np.zeros((frames, 7), np.float32))
        g.create_array("meta/episode_ends", data=np.array([frames], np.int64))
        return path
    ep = RecordedEpisode(index=0, source="synthetic", action=action, task="synthetic",
                         state=np.zeros((frames, 7), np.float32), depth={"front": depth})
    return write_lerobot(path, [ep], _looking_down(height, width, 0.001), version="v2.1",
                         depth_format="png" if fmt == "lerobot_png" else "video")


def _status_bytes(field: str) -> int:
    """A ``/proc/self/status`` memory field in bytes (Linux)."""
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(field + ":")) * 1024


def _memory_child(fmt: str, src: str, out: str, height: int, width: int) -> None:
    """Import ``src`` and print its RSS before, its peak RSS and the seconds (JSON).

    The peak is ``VmHWM`` (reset by ``exec``), not ``getrusage``'s ``ru_maxrss``, which a
    child inherits from the parent it was forked from.
    """
    before = _status_bytes("VmRSS")
    settings = ImportSettings(num_points=512, crop_low=[-0.5, -0.5, 0.05],
                              crop_high=[0.5, 0.5, 0.5], actions=ActionLayout(), val_episodes=0)
    t0 = time.perf_counter()
    if fmt == "zarr_depth":
        import_zarr(src, out, settings, calibration=_looking_down(height, width, 1.0))
    else:
        import_lerobot(src, out, settings)
    peak = _status_bytes("VmHWM")
    print(json.dumps({"before": before, "peak": peak, "seconds": time.perf_counter() - t0}))


def memory_main(a: argparse.Namespace) -> None:
    """Peak import memory of a short and a ten times longer episode, per format."""
    mb = 1 << 20
    rows = []
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        for fmt in a.formats:
            peaks = []
            for n in (a.frames, 10 * a.frames):
                src = _write_synthetic(tmp / f"{fmt}_{n}", fmt, n, a.height, a.width)
                done = subprocess.run(
                    [sys.executable, __file__, "--memory-child", fmt, str(src),
                     str(tmp / f"out_{fmt}_{n}"), "--height", str(a.height),
                     "--width", str(a.width)], capture_output=True, text=True, check=True)
                r = json.loads(done.stdout.strip().splitlines()[-1])
                peaks.append((n, r["before"], r["peak"], r["seconds"]))
            rows.append((fmt, peaks))
    raw_mb = a.height * a.width * 4 / mb
    print(f"one episode of {a.height}x{a.width} depth ({raw_mb:.2f} MB a frame as float32), "
          f"{a.frames} vs {10 * a.frames} frames; RSS in MB, 'import' = peak - before")
    print(f"{'format':<15}{'frames':>7}{'before':>8}{'peak':>8}{'import':>8}{'s':>7}"
          f"{'long/short':>11}")
    for fmt, peaks in rows:
        (_, b0, p0, _), (_, b1, p1, _) = peaks
        ratio = (p1 - b1) / max(p0 - b0, 1)
        for i, (n, before, peak, secs) in enumerate(peaks):
            tail = f"{ratio:>10.2f}x" if i else ""
            print(f"{fmt:<15}{n:>7}{before / mb:>8.0f}{peak / mb:>8.0f}"
                  f"{(peak - before) / mb:>8.0f}{secs:>7.1f}{tail}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="reach")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--image-size", type=int, default=128)
    p.add_argument("--num-points", type=int, default=512)
    p.add_argument("--memory", action="store_true", help="measure peak memory instead")
    p.add_argument("--frames", type=int, default=30, help="--memory: the short episode")
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--formats", nargs="+", default=list(MEMORY_FORMATS),
                   choices=MEMORY_FORMATS)
    p.add_argument("--memory-child", nargs=3, metavar=("FORMAT", "SRC", "OUT"),
                   help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.memory_child:
        _memory_child(*a.memory_child, a.height, a.width)
        return
    if a.memory:
        memory_main(a)
        return
    env_cfg = resolve_env_config(EnvConfig(task=a.task, image_size=a.image_size,
                                           num_points=a.num_points,
                                           max_episode_steps=a.steps))
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        data_cfg = DataConfig(root=str(tmp / "demos"), train_episodes=a.episodes,
                              val_episodes=0, store_depth=True, min_success_steps=0)
        t0 = time.perf_counter()
        collect_demos(env_cfg, data_cfg, progress=False)
        sim_s = time.perf_counter() - t0
        td = load_split(env_cfg, data_cfg, "train")
        frames = td.batch_size[0]
        env = make_env(env_cfg, seed=0)
        env.reset()
        sim = gym_env_of(env).unwrapped
        cam = camera_from_mujoco(sim.model, sim.data, env_cfg.camera, a.image_size,
                                 a.image_size)
        env.close()
        far = 0.5 * cam.far
        cal = CameraRig((CameraCalibration.from_pinhole(cam, env_cfg.camera, depth_scale=0.001,
                                                        depth_range=(0.0, far)),))
        episodes = []
        for e in td.get(keys.EPISODE).unique().tolist():
            ep = td[td.get(keys.EPISODE).flatten() == e]
            episodes.append(RecordedEpisode(
                index=int(e), source="sim", action=ep.get(keys.ACTION).numpy(),
                state=ep.get(keys.ROBOT_STATE).numpy(), task=a.task,
                depth={env_cfg.camera: ep.get(keys.DEPTH).numpy()}))
        settings = ImportSettings(num_points=a.num_points, crop_low=env_cfg.crop_low,
                                  crop_high=env_cfg.crop_high, actions=ActionLayout(),
                                  val_episodes=0)
        rows = [("simulator collection", sim_s)]
        for name, version, fmt in (("lerobot png", "v2.1", "png"),
                                   ("lerobot video", "v3.0", "video")):
            src = write_lerobot(tmp / name.replace(" ", "_"), episodes, cal, version=version,
                                depth_format=fmt, max_depth=far)
            t0 = time.perf_counter()
            import_lerobot(src, tmp / f"out_{fmt}", settings)
            rows.append((name, time.perf_counter() - t0))
        import zarr

        clouds = np.stack([backproject(d, cam) for d in td.get(keys.DEPTH).numpy()])
        g = zarr.open_group(str(tmp / "buf.zarr"), mode="w", zarr_format=2)
        g.create_array("data/point_cloud", data=clouds.astype(np.float32))
        g.create_array("data/state", data=td.get(keys.ROBOT_STATE).numpy())
        g.create_array("data/action", data=td.get(keys.ACTION).numpy())
        g.create_array("meta/episode_ends", data=np.cumsum(
            [len(ep.action) for ep in episodes]).astype(np.int64))
        t0 = time.perf_counter()
        import_zarr(tmp / "buf.zarr", tmp / "out_zarr", settings)
        rows.append(("zarr clouds", time.perf_counter() - t0))
    sim_fps = frames / rows[0][1]
    print(f"{frames} frames of {a.task}, {a.image_size}x{a.image_size} depth, "
          f"{a.num_points} points")
    print(f"{'path':<22}{'seconds':>9}{'frames/s':>10}{'vs sim':>8}")
    for name, s in rows:
        print(f"{name:<22}{s:>9.2f}{frames / s:>10.1f}{frames / s / sim_fps:>7.2f}x")


if __name__ == "__main__":
    main()
