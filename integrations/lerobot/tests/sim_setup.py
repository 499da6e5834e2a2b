"""A tiny MetaWorld BC run (our ``lift3d_rl.training.train``) for the lerobot-eval tests.

Run as a script it trains into ``argv[1]`` (the run dir) and prints the summary.
"""

from __future__ import annotations

import sys
from pathlib import Path

TASK = "button-press"
ENV = {"suite": "metaworld", "task": TASK, "image_size": 64, "num_points": 128,
       "max_episode_steps": 20}
EVAL_SEED_START = 100_000


def bc_config(run_dir: str | Path, demos: str | Path):
    from lift3d_rl.config import (
        BCConfig,
        DataConfig,
        EncoderConfig,
        EnvConfig,
        EvalConfig,
        HeadConfig,
        LoggerConfig,
        OptimConfig,
        PolicyConfig,
    )

    return BCConfig(
        env=EnvConfig(**ENV),
        data=DataConfig(root=str(demos), train_episodes=1, val_episodes=1, min_success_steps=0),
        policy=PolicyConfig(encoder=EncoderConfig(name="lift3d", backbone="tiny", num_tokens=16,
                                                  knn=8, pretrained=False),
                            head=HeadConfig(hidden=[32])),
        optim=OptimConfig(max_steps=3, epochs=1, batch_size=8),
        eval=EvalConfig(episodes=1, seed_start=EVAL_SEED_START, videos=0,
                        persistent_workers=False),
        logger=LoggerConfig(backend="none"), run_dir=str(run_dir))


def train(run_dir: str | Path, demos: str | Path) -> dict:
    from lift3d_rl.training.run import train as bc_train

    return bc_train(bc_config(run_dir, demos))


if __name__ == "__main__":
    root = Path(sys.argv[1])
    print(train(root / "run", root / "demos"))
