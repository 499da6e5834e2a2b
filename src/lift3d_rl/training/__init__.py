"""Behaviour cloning with collector-based evaluation, logging, checkpoints, resume, DDP.

Examples:
    >>> from lift3d_rl.config import BCConfig
    >>> from lift3d_rl.training import train
    >>> summary = train(BCConfig())  # doctest: +SKIP
    >>> summary["best_success_rate"], summary["last_success_rate"]  # doctest: +SKIP
"""

from __future__ import annotations

from lift3d_rl.envs.gl import configure_mujoco_gl

# ``import torchrl.envs`` (below) imports mujoco, which fixes its GL back-end for the
# process: pick it first (idempotent; honours a user-set MUJOCO_GL).
configure_mujoco_gl()

from lift3d_rl.training.bc import (  # noqa: E402
    BCUpdater,
    NonFiniteLossError,
    make_loss,
    make_optimizer,
    make_scheduler,
    validation_loss,
)
from lift3d_rl.training.checkpoint import (  # noqa: E402
    CheckpointMismatchError,
    load_checkpoint,
    save_checkpoint,
)
from lift3d_rl.training.evaluate import eval_seeds, evaluate, make_eval_env  # noqa: E402
from lift3d_rl.training.logger import make_logger  # noqa: E402
from lift3d_rl.training.run import train  # noqa: E402
from lift3d_rl.training.trainer import EpochSampler, RunDir, seed_everything  # noqa: E402

__all__ = [
    "BCUpdater",
    "CheckpointMismatchError",
    "EpochSampler",
    "NonFiniteLossError",
    "RunDir",
    "eval_seeds",
    "evaluate",
    "load_checkpoint",
    "make_eval_env",
    "make_logger",
    "make_loss",
    "make_optimizer",
    "make_scheduler",
    "save_checkpoint",
    "seed_everything",
    "train",
    "validation_loss",
]
