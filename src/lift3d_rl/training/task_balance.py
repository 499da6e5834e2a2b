"""Several tasks in one run: balanced per-task batches and a validation loss per task.

With ``env.task=[a,b,...]`` the demonstrations of all tasks are concatenated
(:func:`lift3d_rl.training.multitask.concat_task_demos`, which tags every step with its
:data:`~lift3d_rl.keys.TASK_INDEX`). By default the loop's
:class:`~lift3d_rl.training.sampler.EpochSampler` shuffles all steps, so a task weighs in
proportion to its steps. ``data.balance_tasks=true`` uses :class:`TaskBalancedSampler`
instead: every task contributes as many samples per epoch as the largest one (a
smaller task's steps repeat, each once before any twice), as LeRobot's and the VLA
recipes' weighted multi-dataset samplers do with equal weights. The per-task validation
loss is :func:`lift3d_rl.training.bc.per_task_validation_losses`.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

from lift3d_rl import keys
from lift3d_rl.training.distributed import DistInfo
from lift3d_rl.training.sampler import EpochSampler

__all__ = ["TaskBalancedSampler", "make_sampler"]


class TaskBalancedSampler(EpochSampler):
    """Seeded epochs in which every task has the same number of samples.

    An epoch has ``num_tasks * max_task_steps`` samples: each task's steps in a fresh
    random order, repeated (re-shuffled) up to ``max_task_steps``, all tasks then shuffled
    together; sharded across DDP ranks as :class:`EpochSampler` does, and replayed
    exactly on resume (the order depends on ``(seed, epoch)`` only).

    Args:
        task_index: ``(N,)`` or ``(N, 1)`` int64 task of every training sample.
        batch_size: as for :class:`EpochSampler`.
        seed: as for :class:`EpochSampler`.
        dist_info: as for :class:`EpochSampler`.
    """

    def __init__(self, task_index: torch.Tensor, batch_size: int, seed: int,
                 dist_info: DistInfo | None = None, *, drop_last: bool = False) -> None:
        task_index = task_index.reshape(-1).cpu()
        self.groups = [torch.nonzero(task_index == t).reshape(-1)
                       for t in torch.unique(task_index).tolist()]
        self.per_task = max(len(g) for g in self.groups)
        super().__init__(len(self.groups) * self.per_task, batch_size, seed, dist_info,
                         drop_last=drop_last)

    def permutation(self, epoch: int) -> torch.Tensor:
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
        parts = []
        for idx in self.groups:
            reps = math.ceil(self.per_task / len(idx))
            order = torch.cat([idx[torch.randperm(len(idx), generator=g)] for _ in range(reps)])
            parts.append(order[: self.per_task])
        every = torch.cat(parts)
        every = every[torch.randperm(len(every), generator=g)]
        return every[self.info.rank :: self.info.world_size][: self.per_rank]


def make_sampler(train_data: TensorDictBase, batch_size: int, seed: int,
                 dist_info: DistInfo | None, balance_tasks: bool, *,
                 drop_last: bool = False) -> EpochSampler:
    """:class:`TaskBalancedSampler` when asked and the data has several tasks, else
    :class:`EpochSampler`."""
    if balance_tasks and keys.TASK_INDEX in train_data.keys():
        task_index = train_data.get(keys.TASK_INDEX)
        if torch.unique(task_index).numel() > 1:
            return TaskBalancedSampler(task_index, batch_size, seed, dist_info,
                                       drop_last=drop_last)
    return EpochSampler(train_data.batch_size[0], batch_size, seed, dist_info,
                        drop_last=drop_last)
