"""The success-rate curve of a run (PNG), drawn with matplotlib's Agg backend."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from lift3d_rl import metrics as M
from lift3d_rl.atomic import atomic_path


def x_range(epochs: Sequence[float]) -> tuple[float, float]:
    """Epoch axis limits: the evaluated epochs with a margin, at least one epoch wide (a
    single evaluation sits in the middle of ``[e - 1, e + 1]``, not on an arbitrary axis)."""
    if not epochs:
        return 0.0, 1.0
    lo, hi = min(epochs), max(epochs)
    pad = 1.0 if hi == lo else max(0.05 * (hi - lo), 0.5)
    return lo - pad, hi + pad


def plot_success_curve(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike,
                       title: str = "") -> Path:
    """Plot ``eval/success_rate`` (and ``val/loss`` on a second axis) against the epoch.

    Args:
        rows: metric rows (``metrics.csv`` rows); rows without a success rate are skipped.
        path: the PNG to write (temp file + rename).
        title: figure title (e.g. the task name).
    """
    import matplotlib.pyplot as plt

    fig = success_figure(rows, title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return Path(path)


def success_figure(rows: Sequence[Mapping[str, Any]], title: str = "") -> Any:
    """The matplotlib figure of :func:`plot_success_curve` (legend below the axes)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    ev = [r for r in rows if r.get(M.EVAL_SUCCESS_RATE, "") != ""]
    epochs = [float(r[M.EPOCH]) for r in ev]
    rates = [100.0 * float(r[M.EVAL_SUCCESS_RATE]) for r in ev]
    fig, ax = plt.subplots(figsize=(5, 3.5), dpi=100)
    handles = ax.plot(epochs, rates, "o-", color="tab:blue", label="success rate (%)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-2, 102)
    ax.set_xlim(*x_range(epochs))
    ax.grid(alpha=0.3)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # epochs are whole numbers
    for x, y in zip(epochs[-1:], rates[-1:], strict=True):  # the last number, readable
        ax.annotate(f"{y:.0f}%", (x, y), textcoords="offset points",
                    xytext=(0, -14 if y > 85 else 6), ha="center", fontsize=8,
                    color="tab:blue")
    val = [(float(r[M.EPOCH]), float(r[M.VAL_LOSS])) for r in ev if r.get(M.VAL_LOSS, "") != ""]
    if val:
        ax2 = ax.twinx()
        handles += ax2.plot(*zip(*val, strict=True), "s--", color="tab:orange",
                            label="validation loss")
        ax2.set_ylabel("validation loss")
    if handles and epochs:
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.22),
                  ncol=len(handles), fontsize=8, frameon=False)  # below: never on the data
    else:
        ax.text(0.5, 0.5, "no evaluation yet", ha="center", va="center",
                transform=ax.transAxes, color="grey")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig
