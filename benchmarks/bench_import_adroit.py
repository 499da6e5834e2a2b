"""Adroit demo import throughput: steps/s of the Minari replay vs plain env stepping.

Records a small Minari dataset locally (minari's DataCollector, random actions, per-step
``get_env_state()`` as in the D4RL datasets) into a temporary ``MINARI_DATASETS_PATH``,
then measures side by side in one run:

* ``env``: the same point-cloud env stepped with the same actions (no replay, no storage);
* ``import (state)``: :func:`lift3d_rl.data.import_minari_demos`, per-step state restore;
* ``import (seed)``: the same episodes replayed open-loop from their reset seeds;

and prints each import's steps/s, its ratio to plain stepping and the replay deviation,
then extrapolates the paper's 100 x 100-step split of one task.

    python benchmarks/bench_import_adroit.py --task door --episodes 4 --steps 50
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time
import warnings
from pathlib import Path

from lift3d_rl.envs.gl import configure_mujoco_gl

configure_mujoco_gl()

import numpy as np  # noqa: E402
import torch  # noqa: E402

from lift3d_rl.config import DataConfig, EnvConfig  # noqa: E402
from lift3d_rl.data import import_minari_demos, read_metadata  # noqa: E402
from lift3d_rl.envs import make_env  # noqa: E402
from lift3d_rl.envs.adroit import make_raw_adroit  # noqa: E402


def record(dataset_id: str, task: str, episodes: int, steps: int, *, states: bool) -> None:
    """A Minari dataset of seeded random-action episodes (seeds 0, 1, ...)."""
    import gymnasium as gym
    import minari

    class WithState(minari.StepDataCallback):
        def __call__(self, env, **kwargs):
            data = super().__call__(env, **kwargs)
            data["info"] = {"success": bool(data["info"].get("success", False)),
                            "state": env.unwrapped.get_env_state()}
            return data

    env = minari.DataCollector(
        gym.make(make_raw_adroit(task).spec.id, max_episode_steps=steps),
        step_data_callback=WithState if states else minari.StepDataCallback,
        record_infos=states,
    )
    rng = np.random.default_rng(0)
    for ep in range(episodes):
        env.reset(seed=ep)
        for _ in range(steps):
            env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
    env.create_dataset(dataset_id, algorithm_name="random (benchmark)")
    env.close()


def bench_env(env_cfg: EnvConfig, episodes: int, steps: int) -> float:
    """Steps/s of the same env stepped with the same kind of actions; like the import's
    own timing, this includes the renderer's start at the first reset."""
    env = make_env(dataclasses.replace(env_cfg, max_episode_steps=steps))
    rng = np.random.default_rng(0)
    action = lambda: torch.from_numpy(  # noqa: E731
        rng.uniform(-1, 1, env.action_spec.shape).astype(np.float32))
    t0 = time.perf_counter()
    for ep in range(episodes):
        td = env.reset(seed=ep)
        for _ in range(steps):
            td = env.step(td.set("action", action()))["next"]
    seconds = time.perf_counter() - t0
    env.close()
    return episodes * steps / seconds


def bench_import(env_cfg: EnvConfig, source: str, root: Path, episodes: int,
                 steps: int) -> dict:
    data = DataConfig(root=str(root / source.replace("/", "_")), train_episodes=episodes,
                      val_episodes=0, min_success_steps=0, episode_steps=steps, source=source)
    meta = read_metadata(import_minari_demos(env_cfg, data, progress=False))
    return meta["replay"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="door")
    parser.add_argument("--camera", default="vil_camera")
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument("--num-points", type=int, default=1024)
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--steps", type=int, default=50)
    args = parser.parse_args()
    torch.set_num_threads(1)
    env_cfg = EnvConfig(suite="adroit", task=args.task, camera=args.camera,
                        image_size=args.image_size, num_points=args.num_points)
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        os.environ["MINARI_DATASETS_PATH"] = str(Path(tmp) / "minari")
        record(f"bench/{args.task}/state-v0", args.task, args.episodes, args.steps, states=True)
        record(f"bench/{args.task}/seed-v0", args.task, args.episodes, args.steps, states=False)
        plain = bench_env(env_cfg, args.episodes, args.steps)
        rows = {mode: bench_import(env_cfg, f"bench/{args.task}/{mode}-v0", Path(tmp),
                                   args.episodes, args.steps) for mode in ("state", "seed")}
    print(f"task={args.task} camera={args.camera} {args.image_size}px {args.num_points} "
          f"points, {args.episodes} episodes x {args.steps} steps, torch threads 1")
    print(f"  env steps (same stack, no replay): {plain:8.1f} steps/s")
    for mode, r in rows.items():
        rate = r["steps_per_second"]
        print(f"  import ({mode:5s}):                 {rate:8.1f} steps/s  "
              f"x{rate / plain:.2f} of plain stepping, max deviation {r['max_deviation']:.2g}")
    rate = rows["state"]["steps_per_second"]
    print(f"  the paper's 100 x 100-step split: ~{100 * 100 / rate / 60:.1f} min per task")


if __name__ == "__main__":
    main()
