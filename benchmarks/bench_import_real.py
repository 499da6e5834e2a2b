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
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from lift3d_rl.envs.gl import configure_mujoco_gl

configure_mujoco_gl()

import numpy as np  # noqa: E402

from lift3d_rl import keys  # noqa: E402
from lift3d_rl.config import DataConfig, EnvConfig  # noqa: E402
from lift3d_rl.data import collect_demos, load_split  # noqa: E402
from lift3d_rl.data.actions import ActionLayout  # noqa: E402
from lift3d_rl.data.calibration import Calibration, calibration_from_pinhole  # noqa: E402
from lift3d_rl.data.export_lerobot import write_lerobot  # noqa: E402
from lift3d_rl.data.import_lerobot import import_lerobot  # noqa: E402
from lift3d_rl.data.import_zarr import import_zarr  # noqa: E402
from lift3d_rl.data.real import ImportSettings, RecordedEpisode  # noqa: E402
from lift3d_rl.envs import make_env, resolve_env_config  # noqa: E402
from lift3d_rl.envs.cameras import camera_from_mujoco  # noqa: E402
from lift3d_rl.envs.stack import gym_env_of  # noqa: E402
from lift3d_rl.envs.transforms import backproject  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="reach")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--image-size", type=int, default=128)
    p.add_argument("--num-points", type=int, default=512)
    a = p.parse_args()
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
        cal = Calibration((calibration_from_pinhole(cam, env_cfg.camera,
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
