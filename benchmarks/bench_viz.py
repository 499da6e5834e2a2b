"""Cost of a point-cloud video frame: our numpy projection vs a matplotlib 3D scatter.

Per frame of an evaluation video (1024 points, 224x224 picture), side by side in this run:

* :func:`lift3d_rl.viz.render_point_cloud` (orthographic projection, height colours,
  z-buffer by sorting: what ``videos/*.mp4`` use),
* a matplotlib ``Axes3D.scatter`` drawn to an RGB array (the "slow 3D plot"), figure
  reused across frames (its best case).

Usage::

    python benchmarks/bench_viz.py                 # 1024 points, 224 px, 50 frames
    python benchmarks/bench_viz.py --points 4096 --size 448
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lift3d_rl.viz import cloud_bounds, height_colours, render_point_cloud


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1024)
    parser.add_argument("--size", type=int, default=224)
    parser.add_argument("--frames", type=int, default=50)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    clouds = rng.random((args.frames, args.points, 3)).astype(np.float32)
    bounds = cloud_bounds(clouds)

    t0 = time.perf_counter()
    for cloud in clouds:
        render_point_cloud(cloud, args.size, bounds=bounds)
    ours = (time.perf_counter() - t0) / args.frames

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dpi = 100
    fig = plt.figure(figsize=(args.size / dpi, args.size / dpi), dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    t0 = time.perf_counter()
    for cloud in clouds:
        ax.cla()
        ax.scatter(*cloud.T, c=height_colours(cloud[:, 2]) / 255.0, s=1)
        ax.view_init(35, -60)
        fig.canvas.draw()
        np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    mpl = (time.perf_counter() - t0) / args.frames
    plt.close(fig)
    print(f"{args.points} points, {args.size}x{args.size} px, {args.frames} frames")
    print(f"render_point_cloud {1e3 * ours:.2f} ms/frame | matplotlib 3D scatter "
          f"{1e3 * mpl:.1f} ms/frame | ratio {mpl / ours:.0f}x")


if __name__ == "__main__":
    main()
