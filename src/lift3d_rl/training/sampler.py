"""The training loop's mini-batches: seeded, shuffled per epoch, sharded across DDP ranks.

:func:`~lift3d_rl.training.loop.fit` draws an epoch's batches from an
:class:`EpochSampler` unless the objective brings its own sampler (``make_sampler``:
:mod:`lift3d_rl.training.task_balance`'s balanced per-task batches).
"""

from __future__ import annotations

from collections.abc import Iterator

import torch

from lift3d_rl.training.distributed import DistInfo

__all__ = ["EpochSampler"]


class EpochSampler:
    """Seeded shuffled mini-batches of one epoch, sharded across DDP ranks.

    Epoch ``e``'s permutation comes from a generator seeded with ``(seed, e)``, so a
    resumed run replays exactly the same batches without storing generator state. Rank
    ``r`` of ``w`` takes ``perm[r::w]`` (truncated to equal length, like
    ``DistributedSampler(drop_last=True)``). A trailing batch of one sample is dropped
    (BatchNorm heads cannot train on it); with ``drop_last`` any trailing partial batch
    is (one batch shape for compiled / CUDA-graph steps).

    Args:
        num_samples: training-split size.
        batch_size: per-rank batch size.
        seed: run seed.
        dist_info: rank and world size.
        drop_last: drop every trailing partial batch.
    """

    def __init__(self, num_samples: int, batch_size: int, seed: int,
                 dist_info: DistInfo | None = None, drop_last: bool = False) -> None:
        info = dist_info or DistInfo()
        if batch_size < 1:
            raise ValueError(f"optim.batch_size must be >= 1; got {batch_size}")
        self.per_rank = num_samples // info.world_size
        if self.per_rank < 2:
            raise ValueError(f"{num_samples} training samples are too few for "
                             f"{info.world_size} rank(s); collect more data")
        if batch_size > self.per_rank:  # one short batch per epoch would pose as an epoch
            raise ValueError(
                f"optim.batch_size={batch_size} is larger than the {self.per_rank} training "
                f"samples per rank ({num_samples} samples, {info.world_size} rank(s)); lower "
                "optim.batch_size or collect more episodes"
            )
        self.num_samples, self.batch_size, self.seed, self.info = (
            num_samples, batch_size, seed, info)
        full, rest = divmod(self.per_rank, batch_size)
        self.steps_per_epoch = full + (1 if rest >= 2 and not drop_last else 0)

    def permutation(self, epoch: int) -> torch.Tensor:
        """This rank's sample order for ``epoch`` (``(per_rank,)`` int64)."""
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
        perm = torch.randperm(self.num_samples, generator=g)
        return perm[self.info.rank :: self.info.world_size][: self.per_rank]

    def batches(self, epoch: int, skip: int = 0) -> Iterator[torch.Tensor]:
        """Index batches of ``epoch``, starting after the first ``skip`` ones."""
        perm = self.permutation(epoch)
        for i in range(skip, self.steps_per_epoch):
            yield perm[i * self.batch_size : (i + 1) * self.batch_size]
