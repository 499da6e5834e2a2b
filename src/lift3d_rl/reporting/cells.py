"""The cells of the results tables: a mean success over the runs a cell expects, or what
is missing (a cell never averages over whatever happens to be there)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from lift3d_rl.reporting.runs import Run

__all__ = ["Cell", "group_cell", "mean_key", "mean_suite", "task_cell"]

_MEAN_PREFIX = "Mean "


@dataclass
class Cell:
    """Mean success (%) of one (method, column) over its expected runs, or what is missing."""

    value: float | None
    std: float | None
    n: int
    expected: int
    missing: str = ""  # human-readable list of missing runs / tasks

    def text(self) -> str:
        if self.value is None:
            return f"n/a ({self.missing})"
        return f"{self.value:.1f}"


def mean_key(suite: str) -> str:
    """The group-cell key of a suite's mean (e.g. ``"Mean adroit"``)."""
    return f"{_MEAN_PREFIX}{suite}"


def mean_suite(key: str) -> str | None:
    """The suite whose mean ``key`` is (the inverse of :func:`mean_key`), else None."""
    return key[len(_MEAN_PREFIX):] if key.startswith(_MEAN_PREFIX) else None


def _mean_std(xs: Sequence[float]) -> tuple[float, float]:
    m = sum(xs) / len(xs)
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / len(xs))


def _describe_missing(missing: list[tuple[str, int]], expected: int) -> str:
    if len(missing) == expected:
        return "no runs"
    by_cam: dict[str, list[int]] = {}
    for cam, seed in missing:
        by_cam.setdefault(cam, []).append(seed)
    parts = [
        f"{cam} seed{'s' if len(s) > 1 else ''} {', '.join(map(str, sorted(s)))}"
        for cam, s in sorted(by_cam.items())
    ]
    return "missing: " + "; ".join(parts)


def task_cell(got: list[Run | None], expected: list[tuple[str, int]], metric: str) -> Cell:
    """Mean (and std) of ``metric`` over the expected (camera, seed) runs; ``n/a`` naming
    the missing ones if any."""
    missing = [cs for cs, r in zip(expected, got, strict=True) if r is None]
    vals = [100.0 * getattr(r, metric) for r in got if r is not None]
    if missing:
        return Cell(None, None, len(vals), len(expected),
                    _describe_missing(missing, len(expected)))
    return Cell(*_mean_std(vals), len(vals), len(expected))


def group_cell(cells: list[Cell | None], members: Sequence[str]) -> Cell:
    """Mean of per-task means; ``n/a`` naming the incomplete tasks if any."""
    bad = [t for t, c in zip(members, cells, strict=True) if c is None or c.value is None]
    n = sum(c.n for c in cells if c is not None)
    expected = sum(c.expected for c in cells if c is not None)
    if bad:
        return Cell(
            None,
            None,
            n,
            expected,
            f"{len(bad)}/{len(members)} tasks incomplete: {', '.join(bad[:3])}"
            + (", ..." if len(bad) > 3 else ""),
        )
    vals = [c.value for c in cells if c is not None and c.value is not None]
    return Cell(sum(vals) / len(vals), None, n, expected)
