"""Break one point-cloud env step into its parts and compare with the official lit-render path.

Parts (medians over ``--reps`` repetitions, same scene, measured side by side in one run):
physics (one MetaWorld step), depth render (``mujoco.Renderer``), back-projection + crop
(the env's static-camera path; the dense path for reference), FPS to N points (NaN drop +
FPS + gather), then the whole observation through the env's own transforms and the whole
TorchRL ``env.step``.
The reference is what the official Lift3D wrapper does each step: a default-lit RGB frame
plus a depth frame through gymnasium's ``MujocoRenderer`` (it does this three times per
step; one RGB + one depth is counted here, which favours the reference).

Targets: post-render work <= 25% of the depth render at 1024 points; the lit RGB + depth path
>= 10x the cost of our whole observation.

Usage::

    python benchmarks/bench_env_step.py --task assembly --camera corner --reps 50
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

from lift3d_rl.envs.gl import configure_mujoco_gl

configure_mujoco_gl()

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from lift3d_rl import keys  # noqa: E402
from lift3d_rl.cameras import backproject  # noqa: E402
from lift3d_rl.config import EnvConfig  # noqa: E402
from lift3d_rl.envs import (  # noqa: E402
    DepthToPointCloud,
    FarthestPointSample,
    MujocoDepthRender,
    camera_from_mujoco,
    make_env,
    make_raw_metaworld,
    resolve_env_config,
    unwrap_metaworld,
)


def median_ms(fn: Callable[[], object], reps: int, warmup: int = 3) -> float:
    """Median wall time of ``fn()`` in milliseconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def lit_reference_ms(task: str, camera: str, size: int, reps: int) -> float:
    """Default-lit RGB + depth through gymnasium's MujocoRenderer (the official path)."""
    from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

    raw = make_raw_metaworld(task, seed=0)
    raw.reset()
    raw.model.vis.global_.offwidth = max(raw.model.vis.global_.offwidth, size)
    raw.model.vis.global_.offheight = max(raw.model.vis.global_.offheight, size)
    renderer = MujocoRenderer(raw.model, raw.data, width=size, height=size, camera_name=camera)

    def both() -> None:
        renderer.render("rgb_array")
        renderer.render("depth_array")

    try:
        return median_ms(both, reps)
    finally:
        renderer.close()
        raw.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="assembly")
    parser.add_argument("--camera", default="corner")
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument("--num-points", type=int, default=1024)
    parser.add_argument("--reps", type=int, default=50)
    parser.add_argument("--lit-reps", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(1)

    cfg = resolve_env_config(EnvConfig(
        task=args.task, camera=args.camera, image_size=args.image_size, num_points=args.num_points
    ))
    env = make_env(cfg, seed=0)
    td = env.reset(seed=0)
    raw = unwrap_metaworld(env)
    render = next(t for t in env.transform if isinstance(t, MujocoDepthRender))
    to_cloud = next(t for t in env.transform if isinstance(t, DepthToPointCloud))
    sample = next(t for t in env.transform if isinstance(t, FarthestPointSample))
    rng = np.random.default_rng(0)

    def physics() -> None:
        raw.step(rng.uniform(-1, 1, 4).astype(np.float32))
        if raw.curr_path_length > 150:
            raw.reset()

    depth, _ = render.render()
    cam = camera_from_mujoco(raw.model, raw.data, cfg.camera, cfg.image_size, cfg.image_size)
    low, high = cfg.crop_low, cfg.crop_high
    dense = torch.from_numpy(backproject(depth, cam, low=low, high=high))
    n_kept = int((~dense.isnan().any(-1)).sum())

    def observation() -> None:
        out = TensorDict({}, batch_size=[])
        sample._call(to_cloud._call(render._call(out)))

    parts = {
        "physics step": median_ms(physics, args.reps),
        "depth render": median_ms(render.render, args.reps),
        "back-projection, dense (ref.)": median_ms(lambda: backproject(depth, cam), args.reps),
        "back-proj + crop, dense (ref.)": median_ms(
            lambda: backproject(depth, cam, low=low, high=high), args.reps
        ),
        # What DepthToPointCloud runs for a world-fixed camera (corner, corner2): the box
        # as a per-pixel depth range, then only the pixels in range are back-projected.
        "back-proj + crop (env path)": median_ms(
            lambda: backproject(depth, cam, low=low, high=high, static=True), args.reps
        ),
    }
    parts["FPS + gather"] = median_ms(
        lambda: sample._call(TensorDict({keys.POINT_CLOUD: dense.clone()})), args.reps
    )
    parts["whole observation"] = median_ms(observation, args.reps)
    action = torch.zeros(4)

    def env_step() -> None:
        nonlocal td
        td["action"] = action.uniform_(-1, 1)
        _, td = env.step_and_maybe_reset(td)

    parts["TorchRL env.step"] = median_ms(env_step, args.reps)
    env.close()
    lit = lit_reference_ms(cfg.task, cfg.camera, cfg.image_size, args.lit_reps)
    parts["lit RGB + depth (gymnasium)"] = lit

    print(
        f"task={cfg.task} camera={cfg.camera} size={cfg.image_size} "
        f"points={cfg.num_points} cropped={n_kept} reps={args.reps}"
    )
    for name, ms in parts.items():
        print(f"  {name:<30s} {ms:8.3f} ms")
    post = parts["back-proj + crop (env path)"] + parts["FPS + gather"]
    post_ratio = post / parts["depth render"]
    speedup = lit / parts["whole observation"]
    print(f"post-render work / depth render = {post_ratio:.1%}  (target <= 25%)")
    print(f"lit RGB+depth / whole observation = {speedup:.1f}x  (target >= 10x)")


if __name__ == "__main__":
    main()
