"""What the behaviour-cloning recipes (``recipes/bc_metaworld.py``, ``recipes/bc_adroit.py``)
share, so that no recipe loads another: run one config, print its headline numbers."""

from __future__ import annotations

import json
import os
from typing import Any

from omegaconf import DictConfig

from lift3d_rl.config import BCConfig
from lift3d_rl.envs.gl import configure_mujoco_gl
from lift3d_rl.training.run import train

__all__ = ["report", "run_bc"]

HEADLINE = ("best_success_rate", "best_epoch", "last_success_rate", "wall_time_s", "run_dir")


def run_bc(cfg: BCConfig | DictConfig) -> dict[str, Any]:
    """Run behaviour cloning for ``cfg``; returns the run summary (also ``summary.json``)."""
    configure_mujoco_gl()  # chosen once in this process, so evaluation workers inherit it
    return train(cfg)


def report(summary: dict[str, Any]) -> None:
    """Print the run's headline numbers (rank 0 under torchrun)."""
    if int(os.environ.get("RANK", "0")) == 0:
        print(json.dumps({k: summary.get(k) for k in HEADLINE}, indent=2))
