"""The success-rate curve of a run (PNG), drawn with matplotlib's Agg backend."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from lift3d_rl.atomic import atomic_path
from lift3d_rl.training import metrics as M


def plot_success_curve(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike,
                       title: str = "") -> Path:
    """Plot ``eval/success_rate`` (and ``val/loss`` on a second axis) against the epoch.

    Args:
        rows: metric rows (``metrics.csv`` rows); rows without a success rate are skipped.
        path: the PNG to write (temp file + rename).
        title: figure title (e.g. the task name).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    ev = [r for r in rows if r.get(M.EVAL_SUCCESS_RATE, "") != ""]
    epochs = [float(r[M.EPOCH]) for r in ev]
    rates = [100.0 * float(r[M.EVAL_SUCCESS_RATE]) for r in ev]
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=100)
    ax.plot(epochs, rates, "o-", color="tab:blue", label="success rate")
    ax.set_xlabel("epoch")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    val = [(float(r[M.EPOCH]), float(r[M.VAL_LOSS])) for r in ev if r.get(M.VAL_LOSS, "") != ""]
    if val:
        ax2 = ax.twinx()
        ax2.plot(*zip(*val, strict=True), "s--", color="tab:orange", label="val loss")
        ax2.set_ylabel("validation loss")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return Path(path)
