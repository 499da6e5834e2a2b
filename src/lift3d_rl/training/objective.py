"""What a training objective gives the loop (:func:`~lift3d_rl.training.loop.fit`).

Behaviour cloning (:mod:`lift3d_rl.training.bc`) and the stage-1 masked autoencoder
(:mod:`lift3d_rl.training.mae`) are :class:`Objective` subclasses; the loop knows them only
through this interface.
"""

from __future__ import annotations

import abc
import math
from typing import Any, ClassVar

import torch
from tensordict import TensorDict, TensorDictBase

__all__ = ["Objective"]


class Objective(abc.ABC):
    """What one training objective contributes to :func:`~lift3d_rl.training.loop.fit`.

    Subclasses set the attributes in ``__init__`` and implement :meth:`update` and
    :meth:`evaluate`.

    Attributes:
        model: the module that trains; its ``state_dict`` is the checkpoint's ``model``.
        optimizer, scheduler: stepped by :meth:`update`; saved and restored by the loop.
        train_data: the training samples, a TensorDict of batch size ``[N]`` (on the
            training device); the loop indexes it with
            :class:`~lift3d_rl.training.sampler.EpochSampler` batches.
        eval_every_epochs: evaluate after every this many epochs (and at the end).
        batch_size: per-rank mini-batch size.
        score_key: the metric of :meth:`evaluate` that picks ``best.pt``.
        score_mode: ``"max"`` or ``"min"``.
        metric_names: every metric name the objective reports (``metrics.csv`` columns).
        name: short name for messages and progress bars ("bc", "mae").
        logger: the run's logger (``None``: none, or not rank 0), set by :func:`fit`, so
            that whoever finishes the run can log its media (plot, videos) there too.

    :meth:`evaluate` may return pictures under :data:`metrics.MEDIA` (``{name: value}``,
    see :func:`~lift3d_rl.training.logger.log_media`); the loop logs them with the scalars.
    """

    name: ClassVar[str] = "objective"
    model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler | None
    train_data: TensorDictBase
    eval_every_epochs: int
    batch_size: int
    score_key: str
    score_mode: str = "max"
    metric_names: tuple[str, ...] = ()
    logger: Any | None = None

    @abc.abstractmethod
    def update(self, batch: TensorDictBase, step: int) -> TensorDict:
        """One gradient step; returns scalars ``loss``, ``grad_norm``, ``lr`` (+ others)."""

    @abc.abstractmethod
    def evaluate(self, epoch: int) -> dict[str, Any]:
        """Metrics after ``epoch`` completed epochs; must hold :attr:`score_key`."""

    def improved(self, score: float, best: float) -> bool:
        """True when ``score`` beats ``best`` (``nan`` = no evaluation yet)."""
        if math.isnan(best):
            return not math.isnan(score)
        return score > best if self.score_mode == "max" else score < best

    def check_finite(self) -> None:
        """Raise if an :meth:`update` since the last check had a non-finite loss.

        Updates need not read their loss on the host (a sync per step): the default
        checks a :class:`~lift3d_rl.training.optim.GradientStep` under ``step_fn``, whose
        ``check_every`` says how often it checks by itself; :func:`fit` calls this before
        every checkpoint and evaluation, so no weights after a bad step are kept.
        """
        check = getattr(getattr(self, "step_fn", None), "check_finite", None)
        if callable(check):
            check()

    def train_metrics(self, means: dict[str, float]) -> dict[str, float]:
        """Map the epoch means of :meth:`update`'s scalars to metric names.

        ``loss`` -> ``train/loss``, ``grad_norm`` -> ``train/grad_norm``, any other key
        ``k`` -> ``train/k``; ``lr`` is reported separately.
        """
        return {f"train/{k}": v for k, v in means.items() if k != "lr"}
