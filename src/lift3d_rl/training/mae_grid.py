"""``reconstructions.png``: what the stage-1 MAE sees and rebuilds, for a few frames.

One row per validation frame, five columns:

1. the RGB frame (its task text above);
2. the **affordance-guided mask** the model trains with: masked patches greyed, the
   affordance patches (score above the threshold) outlined in red;
3. a **random mask** at the same ratio (plain MAE), for comparison;
4. the reconstruction **target** (normalised depth, or RGB for ``mae.target=rgb``);
5. the **reconstruction**: the model's prediction on the masked patches, the target
   pasted on the visible ones (as in MAE's figures).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lift3d_rl.atomic import atomic_path
from lift3d_rl.models.mae.targets import unpatchify

__all__ = ["plot_reconstructions"]


def _masked_rgb(rgb: np.ndarray, mask: np.ndarray, grid: int, patch: int) -> np.ndarray:
    out = rgb.astype(np.float32).copy()
    m = np.kron(mask.reshape(grid, grid).astype(np.float32), np.ones((patch, patch)))
    out = out * (1 - 0.7 * m[..., None]) + 0.7 * 128 * m[..., None]
    return out.clip(0, 255).astype(np.uint8)


def _outline(ax, affordance: np.ndarray, grid: int, patch: int) -> None:
    import matplotlib.patches as mpatches

    for idx in np.flatnonzero(affordance):
        r, c = divmod(int(idx), grid)
        ax.add_patch(mpatches.Rectangle((c * patch - 0.5, r * patch - 0.5), patch, patch,
                                        fill=False, edgecolor="red", linewidth=0.8))


def _image(values: torch.Tensor, patch: int, channels: int) -> np.ndarray:
    """``(N, P * P * C)`` patches -> ``(S, S)`` or ``(S, S, 3)`` array for display."""
    img = unpatchify(values.unsqueeze(0).float(), patch, channels)[0]
    return img[0].numpy() if channels == 1 else img.permute(1, 2, 0).numpy()


_COLUMNS = ("RGB", "affordance mask", "random mask", "target", "reconstruction")


def _draw_row(axes: Any, panels: list[np.ndarray], affordance: np.ndarray, grid: int,
              patch: int, depth_range: tuple[float, float] | None, *, titles: bool) -> None:
    """One frame's row of the grid: the frame, its masks (the affordance outlined), the
    target and the reconstruction (depth in one colour range, RGB stretched to [0, 1])."""
    for j, (ax, panel) in enumerate(zip(axes, panels, strict=True)):
        if j >= 3 and depth_range is not None:
            ax.imshow(panel, cmap="viridis", vmin=depth_range[0], vmax=depth_range[1])
        elif j >= 3:  # backbone-normalised RGB: stretch to [0, 1] for display
            ax.imshow((panel - panel.min()) / max(float(np.ptp(panel)), 1e-6))
        else:
            ax.imshow(panel)
        if j == 1:
            _outline(ax, affordance, grid, patch)
        ax.set_xticks([])
        ax.set_yticks([])
        if titles:
            ax.set_title(_COLUMNS[j], fontsize=9)


def _shown(values: torch.Tensor, patch: int, depth: bool) -> torch.Tensor:
    """The part of each patch's target the grid shows: its depth (the last P*P values) when
    the target holds depth, else its RGB (the first 3*P*P)."""
    pp = patch * patch
    return values[..., -pp:] if depth else values[..., :3 * pp]


def plot_reconstructions(
    path: str | os.PathLike,
    *,
    pixels: torch.Tensor,
    texts: list[str],
    mask: torch.Tensor,
    random_mask: torch.Tensor,
    affordance: torch.Tensor,
    target: torch.Tensor,
    pred: torch.Tensor,
    patch: int,
    target_kind: str,
    title: str = "",
) -> Path:
    """Write the grid (see the module docstring) atomically.

    Args:
        path: the PNG.
        pixels: ``(K, S, S, 3)`` uint8 frames.
        texts: their task texts.
        mask: ``(K, N)`` bool.
        random_mask: ``(K, N)`` bool.
        affordance: ``(K, N)`` bool.
        target: ``(K, N, P * P * C)`` (C = 1, 3 or 4; depth shown when present).
        pred: ``(K, N, P * P * C)``, as ``target``.
        patch: patch side.
        target_kind: ``"depth"``, ``"rgb"`` or ``"rgb+depth"``.
        title: figure title (epoch, losses).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    k, n = mask.shape
    grid = int(round(n**0.5))
    depth_shown = "depth" in target_kind
    target, pred = _shown(target, patch, depth_shown), _shown(pred, patch, depth_shown)
    channels = 1 if depth_shown else 3
    mixed = torch.where(mask.unsqueeze(-1), pred, target)
    fig, axes = plt.subplots(k, 5, figsize=(10, 2.1 * k + 0.4), dpi=100, squeeze=False)
    for i in range(k):
        rgb = pixels[i].numpy()
        panels = [rgb, _masked_rgb(rgb, mask[i].numpy(), grid, patch),
                  _masked_rgb(rgb, random_mask[i].numpy(), grid, patch),
                  _image(target[i], patch, channels), _image(mixed[i], patch, channels)]
        depth_range = (float(target[i].min()), float(target[i].max())) if depth_shown else None
        _draw_row(axes[i], panels, affordance[i].numpy(), grid, patch, depth_range,
                  titles=i == 0)
        axes[i][0].set_ylabel(texts[i][:40] + ("..." if len(texts[i]) > 40 else ""),
                              fontsize=6)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return Path(path)
