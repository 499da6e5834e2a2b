"""Success-rate curves of the results tables' runs (PNG)."""

from __future__ import annotations

import io
import math
import os
from pathlib import Path

from lift3d_rl.atomic import atomic_path
from lift3d_rl.reporting.layout import Tables
from lift3d_rl.reporting.runs import RUN_FORMAT, suite_of

__all__ = ["plot_curves"]


def plot_curves(tables: Tables, path: str | os.PathLike) -> Path:
    """Success-rate curves per method, one panel per task (mean over the cell's runs).

    A method's curve in a panel uses only the epochs every one of its finished runs
    evaluated; the legend gives runs found / expected. Written as PNG (temp file + rename).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    n = len(tables.tasks)
    cols = min(n, 4)
    rows_ = math.ceil(n / cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(4 * cols, 3 * rows_), squeeze=False, dpi=100)
    for ax, task in zip(axes.flat, tables.tasks, strict=False):
        cams = tables.suite_cameras.get(suite_of(task), tables.cameras)
        expected = len(cams) * len(tables.seeds)
        for m in tables.methods:
            curves = [
                dict(r.curve) for r in tables.runs if r.method == m and r.task == task and r.curve
            ]
            if not curves:
                continue
            xs = sorted(set.intersection(*(set(c) for c in curves)))
            ys = [100.0 * sum(c[x] for c in curves) / len(curves) for x in xs]
            ax.plot(xs, ys, "o-", ms=3, label=f"{m} ({len(curves)}/{expected} runs)")
        ax.set_title(task)
        ax.set_xlabel(RUN_FORMAT.curve_x)
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())
    return path
