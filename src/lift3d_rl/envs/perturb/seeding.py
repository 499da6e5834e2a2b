"""Per-episode generators for the perturbations: one scene per (seed, layout seed)."""

from __future__ import annotations

import zlib
from typing import Any

import numpy as np

from lift3d_rl.envs.stack import task_gym

__all__ = ["episode_rng", "layout_seed_of"]


def layout_seed_of(transform: Any) -> int | None:
    """The layout seed of the episode the env under ``transform`` just reset to, or None
    (not inside a :func:`~lift3d_rl.envs.make_env` env, or an unseeded reset)."""
    parent = getattr(transform, "parent", None)
    if parent is None:
        return None
    try:
        return task_gym(parent).layout_seed
    except TypeError:
        return None


def episode_rng(transform: Any, seed: int, salt: str) -> np.random.Generator:
    """A generator seeded by ``(seed, salt, layout seed)``; for an unseeded episode, the
    next draw of a running generator kept on ``transform`` (seeded by ``seed`` alone)."""
    tag = zlib.crc32(salt.encode())
    layout = layout_seed_of(transform)
    if layout is not None:
        return np.random.default_rng([int(seed), tag, int(layout)])
    running = transform.__dict__.get("_running_rng")
    if running is None:
        running = transform.__dict__["_running_rng"] = np.random.default_rng([int(seed), tag])
    return np.random.default_rng(running.integers(2**63))
