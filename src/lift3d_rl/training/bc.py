"""Behaviour-cloning pieces: TorchRL ``BCLoss``, Adam, the lr schedule, ``update(batch)``.

The training step is a small function of a batch TensorDict: zero_grad, forward through
``BCLoss`` (MSE between the policy's ``action`` and the demonstrated ``action``),
backward, gradient averaging across ranks, optional clipping, step.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.objectives import BCLoss

from lift3d_rl import keys
from lift3d_rl.config import OptimConfig
from lift3d_rl.training import distributed

SCHEDULES = ("constant", "cosine")
LOSS_KEY = "loss_bc"


class NonFiniteLossError(FloatingPointError):
    """The BC loss became NaN/inf; the message names the step and the batch statistics."""


def make_loss(policy: TensorDictModuleBase) -> BCLoss:
    """TorchRL ``BCLoss`` with an MSE on :data:`keys.ACTION` (raw policy output)."""
    with warnings.catch_warnings():  # torchrl's internal "target_actor_network_params" note
        warnings.filterwarnings("ignore", message=".*target_actor_network_params.*")
        loss = BCLoss(policy, loss_function="mse")
    loss.set_keys(action=keys.ACTION)
    return loss


def make_optimizer(cfg: OptimConfig, params) -> torch.optim.Adam:
    """Adam with ``cfg.lr``, ``cfg.betas`` and ``cfg.weight_decay`` over trainable params."""
    if len(cfg.betas) != 2:
        raise ValueError(f"optim.betas must have two entries; got {cfg.betas!r}")
    trainable = [p for p in params if p.requires_grad]
    if not trainable:
        raise ValueError("the policy has no trainable parameters")
    return torch.optim.Adam(trainable, lr=cfg.lr, betas=tuple(cfg.betas),
                            weight_decay=cfg.weight_decay)


def lr_factor(cfg: OptimConfig, total_steps: int) -> Callable[[int], float]:
    """Multiplier of ``cfg.lr`` at a given step: linear warm-up, then constant or cosine.

    Args:
        cfg: ``schedule`` ("constant" | "cosine") and ``warmup_fraction`` in [0, 1).
        total_steps: planned gradient steps of the whole run (epochs x steps per epoch).
    """
    if cfg.schedule not in SCHEDULES:
        raise ValueError(f"unknown optim.schedule {cfg.schedule!r}; expected one of {SCHEDULES}")
    if not 0.0 <= cfg.warmup_fraction < 1.0:
        raise ValueError(f"optim.warmup_fraction must be in [0, 1); got {cfg.warmup_fraction}")
    total = max(int(total_steps), 1)
    warmup = int(round(cfg.warmup_fraction * total))
    cosine = cfg.schedule == "cosine"

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        if not cosine:
            return 1.0
        progress = min((step - warmup) / max(total - warmup, 1), 1.0)
        return 0.5 * (1.0 + math.cos(math.pi * progress))

    return factor


def make_scheduler(
    cfg: OptimConfig, optimizer: torch.optim.Optimizer, total_steps: int
) -> torch.optim.lr_scheduler.LambdaLR:
    """``LambdaLR`` stepping once per gradient step with :func:`lr_factor`."""
    return torch.optim.lr_scheduler.LambdaLR(optimizer, lr_factor(cfg, total_steps))


class BCUpdater:
    """One gradient step of behaviour cloning.

    Args:
        loss: a :func:`make_loss` module.
        optimizer: over the policy's trainable parameters.
        scheduler: stepped after every optimiser step (or ``None``).
        grad_clip: max total gradient norm, or ``None`` for no clipping.
    """

    def __init__(self, loss: BCLoss, optimizer: torch.optim.Optimizer,
                 scheduler: torch.optim.lr_scheduler.LRScheduler | None = None,
                 grad_clip: float | None = None) -> None:
        self.loss = loss
        self.optimizer = optimizer
        self.scheduler = scheduler
        self.grad_clip = grad_clip
        self.params = [p for g in optimizer.param_groups for p in g["params"]]

    def update(self, batch: TensorDictBase, step: int) -> TensorDict:
        """Train on ``batch`` (batch size ``[B]``; the policy's in_keys + ``action``).

        Returns:
            Detached TensorDict with ``loss`` (), ``grad_norm`` () and ``lr`` ().

        Raises:
            NonFiniteLossError: if the loss is NaN/inf (names ``step`` and batch stats).
        """
        self.optimizer.zero_grad(set_to_none=True)
        loss = self.loss(batch)[LOSS_KEY]
        if not distributed.all_true(bool(torch.isfinite(loss))):
            where = "" if torch.isfinite(loss) else f" {loss.item()}"
            raise NonFiniteLossError(
                f"non-finite BC loss{where} at step {step}; batch statistics (rank "
                f"{distributed.current().rank}): "
                f"{batch_statistics(batch)}. Lower optim.lr, set optim.grad_clip, or check "
                "the demonstrations for NaNs."
            )
        loss.backward()
        distributed.average_gradients(self.params)
        max_norm = self.grad_clip if self.grad_clip is not None else float("inf")
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params, max_norm)
        self.optimizer.step()
        lr = self.optimizer.param_groups[0]["lr"]
        if self.scheduler is not None:
            self.scheduler.step()
        return TensorDict(loss=loss.detach(), grad_norm=grad_norm.detach(),
                          lr=torch.tensor(lr))

    __call__ = update


def batch_statistics(batch: TensorDictBase) -> dict[str, str]:
    """Per floating leaf: shape, min/max/mean and the count of non-finite values."""
    stats = {}
    for key, value in batch.items(include_nested=True, leaves_only=True):
        if not torch.is_tensor(value) or not value.is_floating_point():
            continue
        finite = torch.isfinite(value)
        v = value[finite]
        rng = (f"min={v.min().item():.4g} max={v.max().item():.4g} mean={v.mean().item():.4g}"
               if v.numel() else "no finite values")
        stats[str(key)] = f"shape={tuple(value.shape)} {rng} non_finite={int((~finite).sum())}"
    return stats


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
