"""Behaviour cloning as an objective of the generic loop (:mod:`lift3d_rl.training.loop`).

The training step is a small function of a batch TensorDict: zero_grad, forward through
TorchRL's ``BCLoss`` (MSE between the policy's ``action`` and the demonstrated ``action``),
backward, gradient averaging across ranks, optional clipping, step
(:class:`~lift3d_rl.training.optim.GradientStep`). Evaluation plays seeded episodes with a
TorchRL collector and adds the validation loss on held-out demonstrations.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.objectives import BCLoss

from lift3d_rl import keys
from lift3d_rl import metrics as M
from lift3d_rl.config import BCConfig
from lift3d_rl.models.token_cache import prepare_training_data
from lift3d_rl.runs.policy import EnvFactory
from lift3d_rl.training import distributed
from lift3d_rl.training.augment import bc_augmentation
from lift3d_rl.training.device import autocast, static_batches
from lift3d_rl.training.evaluate import evaluate
from lift3d_rl.training.objective import Objective
from lift3d_rl.training.optim import (
    FINITE_CHECK_EVERY,
    GradientStep,
    make_optimizer,
    make_scheduler,
)
from lift3d_rl.training.sampler import EpochSampler
from lift3d_rl.training.task_balance import make_sampler

LOSS_KEY = "loss_bc"


def make_loss(policy: TensorDictModuleBase) -> TensorDictModuleBase:
    """The policy's own loss module (``policy.make_loss()``, e.g. DP3's denoising loss), else
    TorchRL ``BCLoss`` with an MSE on :data:`keys.ACTION` (raw policy output).

    Either reads a batch TensorDict and writes the scalar ``loss_bc``.
    """
    own = getattr(policy, "make_loss", None)
    if own is not None:
        return own()
    with warnings.catch_warnings():  # torchrl's internal "target_actor_network_params" note
        warnings.filterwarnings("ignore", message=".*target_actor_network_params.*")
        loss = BCLoss(policy, loss_function="mse")
    loss.set_keys(action=keys.ACTION)
    return loss


class BCUpdater(GradientStep):
    """One gradient step of behaviour cloning.

    Args:
        loss: a :func:`make_loss` module.
        optimizer: over the policy's trainable parameters.
        scheduler: stepped after every optimiser step (or ``None``).
        grad_clip: max total gradient norm, or ``None`` for no clipping.
        precision: ``"fp32"`` or ``"bf16"`` (autocast of the forward pass and loss).
        check_every: steps between host reads of the loss's finiteness (:class:`GradientStep`).
    """

    def __init__(self, loss: BCLoss, optimizer: torch.optim.Optimizer,
                 scheduler: torch.optim.lr_scheduler.LRScheduler | None = None,
                 grad_clip: float | None = None, precision: str = "fp32",
                 check_every: int = 1) -> None:
        super().__init__(loss, optimizer, scheduler, grad_clip, loss_key=LOSS_KEY, name="BC",
                         precision=precision, check_every=check_every)
        self.loss = loss


@torch.no_grad()
def validation_loss(loss: BCLoss, data: TensorDictBase, batch_size: int) -> float:
    """Mean BC loss over ``data`` (batch ``[M]``) in eval mode, in chunks of ``batch_size``.

    Restores the policy's train/eval mode afterwards.
    """
    if data.batch_size[0] == 0:
        raise ValueError("the validation split is empty; set data.val_episodes >= 1")
    module = loss.actor_network
    was_training = module.training
    module.eval()
    try:
        total, count = 0.0, 0
        for start in range(0, data.batch_size[0], batch_size):
            chunk = data[start : start + batch_size]
            total += loss(chunk)[LOSS_KEY].item() * chunk.batch_size[0]
            count += chunk.batch_size[0]
    finally:
        module.train(was_training)
    return total / count


def per_task_validation_losses(loss: BCLoss, data: TensorDictBase, tasks: Sequence[str],
                               batch_size: int) -> dict[str, float]:
    """``val/<task>/loss`` for every task of ``data`` (steps tagged with ``task_index``,
    :func:`lift3d_rl.training.multitask.concat_task_demos`)."""
    if keys.TASK_INDEX not in data.keys():
        return {}
    task_index = data.get(keys.TASK_INDEX).reshape(-1)
    out = {}
    for i, task in enumerate(tasks):
        rows = torch.nonzero(task_index == i).reshape(-1)
        if len(rows):
            out[M.task_metric(task, M.VAL_LOSS)] = validation_loss(loss, data[rows], batch_size)
    return out


class BCObjective(Objective):
    """Behaviour cloning of ``policy`` on demonstrations, scored by evaluation success.

    A policy may bring its own training pieces (DP3 does): ``make_loss()`` (see
    :func:`make_loss`), ``training_samples(steps, fit=...)`` (turns the flat demonstration
    steps into its training samples, fitting its statistics on the training split) and
    ``after_optimizer_step()`` (run after every optimiser step).

    Args:
        cfg: the run config (``optim``, ``eval``, ``env``).
        policy: reads observation keys, writes ``action``.
        train_data: demonstration steps, batch ``[N]`` (observation keys + ``action``).
        val_data: held-out demonstration steps, batch ``[M]``.
        env_factory: replaces ``lift3d_rl.envs.make_env`` for evaluation (tests).
    """

    name = "bc"
    score_key = M.EVAL_SUCCESS_RATE
    metric_names = M.BC_METRICS

    def __init__(self, cfg: BCConfig, policy: TensorDictModuleBase, train_data: TensorDictBase,
                 val_data: TensorDictBase, *, env_factory: EnvFactory | None = None) -> None:
        self.cfg, self.env_factory = cfg, env_factory
        self.tasks = cfg.env.tasks
        if len(self.tasks) > 1:  # evaluated per task (training/multitask.py)
            self.metric_names = (*M.BC_METRICS, *M.task_metric_names(self.tasks))
        self.model = policy
        samples = getattr(policy, "training_samples", None)  # e.g. DP3's history/chunk windows
        if samples is not None:
            train_data, val_data = samples(train_data, fit=True), samples(val_data)
        self.train_data, self.val_data = train_data, val_data
        self.augment = bc_augmentation(cfg, train_data, policy)  # None: augment.* all off
        # FPS centres + kNN groups once per demonstration cloud (not under augmentation)
        self.token_cache = ("off" if self.augment is not None
                            else prepare_training_data(cfg, policy, train_data, val_data))
        self.batch_size = cfg.optim.batch_size
        self.eval_every_epochs = cfg.eval.every_epochs
        self.loss = make_loss(policy)
        self.optimizer = make_optimizer(cfg.optim, policy.parameters())
        after_step = getattr(policy, "after_optimizer_step", None)  # e.g. an EMA of weights
        if after_step is not None:
            self.optimizer.register_step_post_hook(lambda *_: after_step())
        steps = self.make_sampler(distributed.current()).steps_per_epoch
        self.scheduler = make_scheduler(cfg.optim, self.optimizer, cfg.optim.epochs * steps)
        self.step_fn = BCUpdater(self.loss, self.optimizer, self.scheduler, cfg.optim.grad_clip,
                                 precision=cfg.precision, check_every=FINITE_CHECK_EVERY)

    def make_sampler(self, info: Any) -> EpochSampler:
        """The loop's batches: balanced over the tasks with ``data.balance_tasks``."""
        return make_sampler(self.train_data, self.batch_size, self.cfg.seed, info,
                            self.cfg.data.balance_tasks, drop_last=static_batches(self.cfg))

    def update(self, batch: TensorDictBase, step: int) -> TensorDict:
        if self.augment is not None:
            batch = self.augment.at_step(batch, step)
        return self.step_fn(batch, step)

    def evaluate(self, epoch: int) -> dict[str, Any]:
        # a task list: per-task metrics and their mean (training/multitask.py)
        results = evaluate(self.model, self.cfg.env, self.cfg.eval, env_factory=self.env_factory,
                           point_cloud_sample=self.logger is not None)  # for wandb's 3D view
        with autocast(self.step_fn.device, self.cfg.precision):
            results[M.VAL_LOSS] = validation_loss(self.loss, self.val_data, self.batch_size)
            if len(self.tasks) > 1:  # val/<task>/loss
                results |= per_task_validation_losses(self.loss, self.val_data, self.tasks,
                                                      self.batch_size)
        return results
