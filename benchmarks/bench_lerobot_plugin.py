"""Training samples/s: ``lerobot-train --policy.type=lift3d`` vs ``recipes/bc_offline.py``.

Same LeRobot RGB-D dataset, same model (tiny Lift3D by default), same batch size, one run,
side by side. LeRobot's path decodes depth and rebuilds every cloud per sample in its
preprocessor (the plugin's ``lift3d_depth_to_cloud`` step), or with
``--policy.cache_clouds=true`` reuses each frame's cloud after the first epoch; ours
imports the recording once (``import_lerobot``: clouds made and cached) and trains on the
cached clouds. Prints the rates and their ratios.

Runs in the LeRobot venv (it needs LeRobot and lift3d_rl)::

    PYTHONPATH=src:integrations/lerobot/src "$(scripts/lerobot_venv.sh --print-python --plugin)" \\
        benchmarks/bench_lerobot_plugin.py                    # the golden depth_mm_image
    ... benchmarks/bench_lerobot_plugin.py --root /data/pick --calibration cal.yaml \\
        --num-points 1024 --batch 32 --steps 200 --full-size  # a real dataset

LeRobot's rate is its own ``smp/s`` log field (the first log window, with start-up, is
dropped); ours is ``time/train_samples_per_s`` of ``metrics.csv`` (per epoch, the first
dropped). Both: medians.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "integrations" / "lerobot" / "tests"))

TINY_ENCODER = {"backbone": "tiny", "num_tokens": 16, "knn": 8, "tokenizer_stages": 1}


def lerobot_rate(tmp: Path, root: Path, cal: Path, args: argparse.Namespace,
                 cache: bool = False) -> float:
    from plugin_env import plugin_env

    enc = [] if args.full_size else [f"--policy.encoder.{k}={v}" for k, v in TINY_ENCODER.items()]
    cmd = [sys.executable, "-m", "lerobot.scripts.lerobot_train", "--policy.type=lift3d",
           f"--dataset.repo_id=bench/{root.name}", f"--dataset.root={root}",
           f"--policy.calibration_file={cal}", f"--policy.num_points={args.num_points}",
           f"--policy.crop_low={json.dumps(args.crop_low).replace(' ', '')}",
           f"--policy.crop_high={json.dumps(args.crop_high).replace(' ', '')}",
           *enc, "--policy.head.hidden=[32]", f"--policy.device={args.device}",
           "--policy.push_to_hub=false", f"--steps={args.steps}", f"--batch_size={args.batch}",
           f"--num_workers={args.workers}", "--log_freq=5", f"--save_freq={args.steps}",
           f"--output_dir={tmp / ('lerobot_cached' if cache else 'lerobot')}",
           "--wandb.enable=false", f"--policy.cache_clouds={str(cache).lower()}"]
    run = subprocess.run(cmd, env=plugin_env(tmp), capture_output=True, text=True)
    if run.returncode:
        raise SystemExit((run.stdout + run.stderr)[-4000:])
    rates = [float(m) for m in re.findall(r"smp/s:([0-9.]+)", run.stdout + run.stderr)]
    return statistics.median(rates[1:] or rates)


def ours_rate(tmp: Path, root: Path, cal: Path, args: argparse.Namespace) -> float:
    from lift3d_rl.config import (
        EncoderConfig,
        EvalConfig,
        HeadConfig,
        LoggerConfig,
        OfflineBCConfig,
        OptimConfig,
        PolicyConfig,
    )
    from lift3d_rl.data.lerobot.recordings import import_lerobot
    from lift3d_rl.data.recordings import ImportSettings
    from lift3d_rl.training.logger import read_metrics_csv
    from lift3d_rl.training.offline import train_offline

    ds = import_lerobot(root, tmp / "imported", ImportSettings(
        num_points=args.num_points, crop_low=args.crop_low, crop_high=args.crop_high,
        val_episode_ids=[1]), calibration=cal)
    enc = EncoderConfig(name="lift3d", **({} if args.full_size else TINY_ENCODER))
    run = tmp / "ours"
    cfg = OfflineBCConfig(
        dataset=str(ds), run_dir=str(run), device=args.device,
        policy=PolicyConfig(encoder=enc, head=HeadConfig(name="mlp", hidden=[32])),
        optim=OptimConfig(batch_size=args.batch, epochs=10**6, max_steps=args.steps),
        eval=EvalConfig(every_epochs=10**6), logger=LoggerConfig(backend="csv"),
        replay_episodes=0)
    train_offline(cfg)
    rows = read_metrics_csv(run / "metrics.csv")
    rates = [r["time/train_samples_per_s"] for r in rows if r.get("time/train_samples_per_s")]
    return statistics.median(rates[1:] or rates)


def main() -> None:
    from golden_setup import CROP_HIGH, CROP_LOW, GOLDEN, NUM_POINTS, write_calibration

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--root", type=Path, default=GOLDEN / "depth_mm_image")
    p.add_argument("--calibration", type=Path, default=None,
                   help="calibration file (default: the golden scene's)")
    p.add_argument("--num-points", type=int, default=NUM_POINTS)
    p.add_argument("--crop-low", type=float, nargs=3, default=CROP_LOW)
    p.add_argument("--crop-high", type=float, nargs=3, default=CROP_HIGH)
    p.add_argument("--batch", type=int, default=5)  # the golden train split: 5 frames
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--workers", type=int, default=0, help="lerobot-train --num_workers")
    p.add_argument("--device", default="cpu")
    p.add_argument("--full-size", action="store_true", help="the default Lift3D encoder")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        cal = args.calibration or write_calibration(args.root.name, tmp / "cal.json")
        lerobot = lerobot_rate(tmp, args.root, cal, args)
        cached = lerobot_rate(tmp, args.root, cal, args, cache=True)
        ours = ours_rate(tmp, args.root, cal, args)
    print(f"dataset {args.root} | {args.num_points} points | batch {args.batch} | "
          f"{args.steps} steps | {args.device}")
    print(f"lerobot-train (depth decoded, clouds rebuilt per sample): {lerobot:8.1f} samples/s")
    print(f"lerobot-train --policy.cache_clouds=true:                {cached:8.1f} samples/s")
    print(f"bc_offline    (cached clouds of the import):             {ours:8.1f} samples/s")
    print(f"ratio lerobot / ours: {lerobot / ours:.2f} (cache_clouds: {cached / ours:.2f})")


if __name__ == "__main__":
    main()
