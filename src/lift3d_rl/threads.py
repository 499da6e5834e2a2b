"""Torch intra-op thread control for the simulator-bound loops (collection, rollouts)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

__all__ = ["torch_threads"]


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run a block with ``n`` torch intra-op threads (``None``: unchanged), then restore.

    Batch-1 policy calls and per-step cloud gathers gain nothing from more threads, and
    OpenMP workers that compete with the software renderer (llvmpipe) for the cores stall:
    on a busy 2-core machine the tiny policy took 0.85 s per call with 2 threads and
    0.009 s with 1; gathering 1024 cloud rows ~11 ms against ~0.03 ms.

    Raises:
        ValueError: ``n < 1``.
    """
    if n is None:
        yield
        return
    if n < 1:
        raise ValueError(f"torch_threads must be >= 1 or null; got {n}")
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
