"""Wider initial layouts: MetaWorld's object/goal sampling box widened by a factor."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["widen_reset_space"]


def widen_reset_space(raw: Any, factor: float, table_low: Sequence[float],
                      table_high: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Widen the x and y ranges of a MetaWorld env's ``_random_reset_space`` by ``factor``.

    The reset vector is a sequence of xyz triples (object, then goal positions); each x/y
    range keeps its centre, its half-width is multiplied by ``factor``, and it is clipped
    to the table-top region. z ranges and fixed coordinates (zero width) are unchanged.
    The layout seed still picks the layout (the env's own seeded RNG draws from the box).

    Returns:
        The new ``(low, high)``.

    Raises:
        ValueError: ``factor < 1``, or an env without MetaWorld's reset box.
    """
    from gymnasium.spaces import Box

    if factor < 1:
        raise ValueError(f"eval.perturb.layout.factor must be >= 1; got {factor}")
    space = getattr(raw, "_random_reset_space", None)
    if space is None or space.low.size % 3:
        raise ValueError("wider layouts need MetaWorld's reset box (_random_reset_space of "
                         f"xyz triples); {type(raw).__name__} has none")
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    centre, half = (low + high) / 2, (high - low) / 2 * factor
    new_low, new_high = low.copy(), high.copy()
    for axis in (0, 1):
        sl = slice(axis, None, 3)
        lo_t, hi_t = table_low[axis], table_high[axis]
        new_low[sl] = np.maximum(centre[sl] - half[sl], min(lo_t, low[sl].min()))
        new_high[sl] = np.minimum(centre[sl] + half[sl], max(hi_t, high[sl].max()))
    raw._random_reset_space = Box(new_low, new_high, dtype=np.float64)
    return new_low, new_high
