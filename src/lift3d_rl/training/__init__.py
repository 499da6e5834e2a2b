"""Behaviour cloning with collector-based evaluation, logging, checkpoints, resume, DDP.

A run's files (its directory, checkpoints, saved config, policy builder) are
:mod:`lift3d_rl.runs`'s, which evaluation, reporting and deployment read too.

Examples:
    >>> from lift3d_rl.config import BCConfig
    >>> from lift3d_rl.training import train
    >>> summary = train(BCConfig())  # doctest: +SKIP
    >>> summary["best_success_rate"], summary["last_success_rate"]  # doctest: +SKIP
"""

from __future__ import annotations

from lift3d_rl.training.bc import BCObjective, BCUpdater, make_loss, validation_loss
from lift3d_rl.training.claim import claim_run_dir
from lift3d_rl.training.evaluate import eval_seeds, evaluate, make_eval_env
from lift3d_rl.training.logger import make_logger
from lift3d_rl.training.loop import TrainState, fit, seed_everything
from lift3d_rl.training.objective import Objective
from lift3d_rl.training.optim import (
    GradientStep,
    NonFiniteLossError,
    make_optimizer,
    make_scheduler,
)
from lift3d_rl.training.run import train
from lift3d_rl.training.sampler import EpochSampler

__all__ = [
    "BCObjective",
    "BCUpdater",
    "EpochSampler",
    "GradientStep",
    "NonFiniteLossError",
    "Objective",
    "TrainState",
    "claim_run_dir",
    "eval_seeds",
    "evaluate",
    "fit",
    "make_eval_env",
    "make_logger",
    "make_loss",
    "make_optimizer",
    "make_scheduler",
    "seed_everything",
    "train",
    "validation_loss",
]
