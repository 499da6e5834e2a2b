"""What the behaviour-cloning recipes (``recipes/bc_metaworld.py``, ``recipes/bc_adroit.py``)
share, so that no recipe loads another: run one config, print its headline numbers."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from typing import Any

from omegaconf import DictConfig

from lift3d_rl.config import BCConfig
from lift3d_rl.envs.gl import configure_mujoco_gl
from lift3d_rl.training.run import train

__all__ = ["INTERRUPTED", "report", "run_bc", "run_recipe"]

INTERRUPTED = 130  # the exit status of a command stopped by Ctrl-C (128 + SIGINT)

HEADLINE = ("best_success_rate", "best_epoch", "last_success_rate", "wall_time_s", "run_dir")


def run_bc(cfg: BCConfig | DictConfig) -> dict[str, Any]:
    """Run behaviour cloning for ``cfg``; returns the run summary (also ``summary.json``)."""
    configure_mujoco_gl()  # chosen once in this process, so evaluation workers inherit it
    return train(cfg)


def report(summary: dict[str, Any]) -> None:
    """Print the run's headline numbers (rank 0 under torchrun)."""
    if int(os.environ.get("RANK", "0")) == 0:
        print(json.dumps({k: summary.get(k) for k in HEADLINE}, indent=2))


def run_recipe(main: Callable[[], Any]) -> None:
    """Run a recipe's ``@hydra.main`` function; on Ctrl-C exit with status 130, quietly.

    The run has already said how to resume it (one line naming ``resume=<dir>``); the
    ``KeyboardInterrupt``'s traceback, and what native libraries print while the
    interpreter tears down in the middle of their calls (an interrupted evaluation's EGL
    contexts and env workers), would bury that line. So stderr is closed for the shutdown;
    files were already written atomically and the run directory's lock ends with the
    process.
    """
    try:
        main()
    except KeyboardInterrupt:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        sys.stderr = open(os.devnull, "w")  # kept open until the exit
        sys.exit(INTERRUPTED)
