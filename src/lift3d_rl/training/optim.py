"""Objective-agnostic optimisation: Adam, the lr schedule, and one gradient step.

:class:`GradientStep` is the small pure training step every objective uses (BC, stage-1
MAE): zero_grad, loss, a finiteness check that names the step and the batch statistics,
backward, gradient averaging across DDP ranks, optional clipping, optimiser and scheduler
step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import torch
from tensordict import TensorDict, TensorDictBase

from lift3d_rl.config import OptimConfig
from lift3d_rl.training import distributed
from lift3d_rl.training.device import autocast

SCHEDULES = ("constant", "cosine")
OPTIMIZERS = {"adam": torch.optim.Adam, "adamw": torch.optim.AdamW}

LossFn = Callable[[TensorDictBase], TensorDictBase]


class NonFiniteLossError(FloatingPointError):
    """The loss became NaN/inf; the message names the step and the batch statistics."""


# Steps between two host reads of the finiteness flag in training runs (the objectives'
# GradientStep): reading a device value syncs host and device, which stalls a GPU's queue
# of launches every step; 10 steps is also the progress bar's refresh of the loss.
FINITE_CHECK_EVERY = 10


def make_optimizer(cfg: OptimConfig, params: Iterable[torch.nn.Parameter]) -> torch.optim.Adam:
    """``cfg.optimizer`` (Adam or AdamW) with ``cfg.lr``, ``cfg.betas``, ``cfg.weight_decay``."""
    if len(cfg.betas) != 2:
        raise ValueError(f"optim.betas must have two entries; got {cfg.betas!r}")
    if cfg.optimizer not in OPTIMIZERS:
        raise ValueError(f"unknown optim.optimizer {cfg.optimizer!r}; expected one of "
                         f"{sorted(OPTIMIZERS)}")
    trainable = [p for p in params if p.requires_grad]
    if not trainable:
        raise ValueError("the model has no trainable parameters")
    return OPTIMIZERS[cfg.optimizer](trainable, lr=cfg.lr, betas=tuple(cfg.betas),
                                     weight_decay=cfg.weight_decay)


def lr_factor(cfg: OptimConfig, total_steps: int) -> Callable[[int], float]:
    """Multiplier of ``cfg.lr`` at a given step: linear warm-up, then constant or cosine.

    Args:
        cfg: ``schedule`` ("constant" | "cosine") and ``warmup_fraction`` in [0, 1) (or
            ``warmup_steps``, which takes precedence).
        total_steps: planned gradient steps of the whole run (epochs x steps per epoch).
    """
    if cfg.schedule not in SCHEDULES:
        raise ValueError(f"unknown optim.schedule {cfg.schedule!r}; expected one of {SCHEDULES}")
    if not 0.0 <= cfg.warmup_fraction < 1.0:
        raise ValueError(f"optim.warmup_fraction must be in [0, 1); got {cfg.warmup_fraction}")
    total = max(int(total_steps), 1)
    warmup = int(round(cfg.warmup_fraction * total))
    if cfg.warmup_steps is not None:
        if cfg.warmup_steps < 0:
            raise ValueError(f"optim.warmup_steps must be >= 0 or null; got {cfg.warmup_steps}")
        warmup = min(cfg.warmup_steps, total - 1)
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


class GradientStep:
    """One gradient step on a batch TensorDict.

    Args:
        loss_fn: ``batch -> TensorDict`` holding the scalar to minimise under
            ``loss_key`` and, optionally, other scalars to report (loss components).
        optimizer: over the trainable parameters.
        scheduler: stepped after every optimiser step (or ``None``).
        grad_clip: max total gradient norm, or ``None`` for no clipping.
        loss_key: entry of ``loss_fn``'s output that is minimised.
        name: what the loss is called in error messages ("BC", "MAE").
        precision: ``"fp32"``, or ``"bf16"``: the loss (forward pass) runs under
            ``torch.autocast`` on the parameters' device; backward and the step stay fp32.
        check_every: read the loss's finiteness on the host every this many steps. ``1``
            (default): every step, raising before the bad step's update. More: the steps
            in between only update a flag on the device (no host sync); the check raises
            for the first bad step of the interval, naming it, its loss and its batch. A
            bad step's update has then already reached the weights: call
            :meth:`check_finite` before saving them (:func:`~lift3d_rl.training.loop.fit`
            does, before every checkpoint and at every epoch end).
    """

    def __init__(self, loss_fn: LossFn, optimizer: torch.optim.Optimizer,
                 scheduler: torch.optim.lr_scheduler.LRScheduler | None = None,
                 grad_clip: float | None = None, *, loss_key: str = "loss",
                 name: str = "training", precision: str = "fp32",
                 check_every: int = 1) -> None:
        if check_every < 1:
            raise ValueError(f"check_every must be >= 1; got {check_every}")
        self.check_every = int(check_every)
        # unchecked steps: (step, batch), and on the device: any non-finite loss yet, the
        # first bad step and its loss
        self._pending: list[tuple[int, TensorDictBase]] = []
        self._bad: torch.Tensor | None = None
        self._first: torch.Tensor | None = None
        self._first_loss: torch.Tensor | None = None
        self.loss_fn = loss_fn
        self.optimizer = optimizer
        self.scheduler = scheduler
        self.grad_clip = grad_clip
        self.loss_key = loss_key
        self.name = name
        self.params = [p for g in optimizer.param_groups for p in g["params"]]
        self.precision = precision
        self.device = self.params[0].device if self.params else torch.device("cpu")
        autocast(self.device, precision)  # rejects an unknown precision now

    def update(self, batch: TensorDictBase, step: int) -> TensorDict:
        """Train on ``batch`` (batch size ``[B]``).

        Returns:
            Detached TensorDict with ``loss`` (), ``grad_norm`` (), ``lr`` () and the other
            scalar entries of the loss output.

        Raises:
            NonFiniteLossError: at a check (``check_every``) when a loss since the last
                one was NaN/inf (names the step, its loss and its batch statistics).
        """
        self.optimizer.zero_grad(set_to_none=True)
        if self.device.type == "cuda":  # a new step for CUDA graphs (compile_mode=reduce-overhead)
            torch.compiler.cudagraph_mark_step_begin()
        with autocast(self.device, self.precision):
            out = self.loss_fn(batch)
        loss = out[self.loss_key].float()
        self._record(loss.detach(), step, batch)
        if len(self._pending) >= self.check_every:
            self.check_finite()  # before this step's update reaches the weights
        loss.backward()
        distributed.average_gradients(self.params)
        max_norm = self.grad_clip if self.grad_clip is not None else float("inf")
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params, max_norm)
        self.optimizer.step()
        lr = self.optimizer.param_groups[0]["lr"]
        if self.scheduler is not None:
            self.scheduler.step()
        result = TensorDict(loss=loss.detach(), grad_norm=grad_norm.detach(),
                            lr=torch.tensor(lr))
        for key, value in out.items():
            if key != self.loss_key and torch.is_tensor(value) and value.numel() == 1:
                result[key] = value.detach().reshape(())
        return result

    __call__ = update

    def _record(self, loss: torch.Tensor, step: int, batch: TensorDictBase) -> None:
        """Note ``loss``'s finiteness on its device (no host sync)."""
        bad = ~torch.isfinite(loss)
        at = torch.full_like(loss, step, dtype=torch.int64)
        if self._bad is None or self._first is None or self._first_loss is None:
            self._bad, self._first, self._first_loss = bad, at, loss
        else:
            new = bad & ~self._bad  # the first bad step of the interval
            self._first = torch.where(new, at, self._first)
            self._first_loss = torch.where(new, loss, self._first_loss)
            self._bad = self._bad | bad
        self._pending.append((step, batch))

    def check_finite(self) -> None:
        """Read the flag of the steps since the last check (one host sync; on every DDP
        rank together) and forget them.

        Raises:
            NonFiniteLossError: one of those steps had a NaN/inf loss.
        """
        if not self._pending or self._bad is None:
            return
        pending, bad = self._pending, bool(self._bad)
        first, first_loss = self._first, self._first_loss
        self._pending, self._bad, self._first, self._first_loss = [], None, None, None
        if distributed.all_true(not bad):
            return
        steps = (f"steps {pending[0][0]}-{pending[-1][0]}" if len(pending) > 1
                 else f"step {pending[0][0]}")
        if bad and first is not None and first_loss is not None:
            at = int(first.item())
            batch = next(b for s, b in pending if s == at)
            where = (f" {first_loss.item()} at step {at}"
                     + (f" (checked {steps})" if len(pending) > 1 else ""))
            rank = distributed.current().rank
            stats = f"batch statistics (rank {rank}): {batch_statistics(batch)}"
        else:  # another rank's loss
            where = f" on another rank, in {steps}"
            stats = f"this rank (rank {distributed.current().rank}) was finite"
        raise NonFiniteLossError(
            f"non-finite {self.name} loss{where}; {stats}. Lower optim.lr, set "
            "optim.grad_clip, or check the training data for NaNs."
        )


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
