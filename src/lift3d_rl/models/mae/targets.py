"""Reconstruction targets and the two L1 losses of the task-aware MAE.

Depth targets (the paper reconstructs depth; its normalisation is not specified). A depth
reading ``<= 0`` or non-finite is **invalid** (no sensor return) and weighs nothing in the
loss; readings beyond ``max_depth`` (MuJoCo's far-plane background, a window) are clamped
to ``max_depth``. Then, by ``depth_norm``:

* ``"image"`` (default): standardise each frame over its valid pixels,
  ``(d - mean) / std``. Scale- and shift-free, so frames from cameras at different
  distances (real datasets mix many) give comparable targets, while the geometry inside
  the frame (which surface is in front of which, how far apart) is kept. Patches are
  reconstructed in the frame's coordinate, so the decoder must place each masked patch
  relative to the visible ones, which is the 3D cue stage 2 needs.
* ``"patch"``: standardise each patch (MAE's ``norm_pix_loss`` applied to depth): only the
  local shape of the surface, not its distance.
* ``"metric"``: ``d / max_depth`` in [0, 1]: absolute metres; ties the model to one camera
  set-up.

RGB targets are the backbone-normalised input pixels ``(x / 255 - mean) / std``; for
``"rgb+depth"`` each patch holds ``P * P * 3`` RGB values followed by ``P * P`` depth values.
"""

from __future__ import annotations

import torch

__all__ = [
    "DEPTH_NORMS",
    "TARGETS",
    "depth_target",
    "l1_distillation",
    "masked_l1",
    "patchify",
    "rgb_target",
    "target_channels",
    "unpatchify",
]

TARGETS = ("depth", "rgb", "rgb+depth")
DEPTH_NORMS = ("image", "patch", "metric")
_EPS = 1e-6


def target_channels(target: str) -> int:
    """Channels per pixel of a reconstruction target (depth 1, rgb 3, rgb+depth 4)."""
    if target not in TARGETS:
        raise ValueError(f"unknown mae.target {target!r}; expected one of {list(TARGETS)}")
    return {"depth": 1, "rgb": 3, "rgb+depth": 4}[target]


def patchify(x: torch.Tensor, patch: int) -> torch.Tensor:
    """``(B, C, S, S)`` -> ``(B, N, P * P * C)``, patches row-major, pixels then channels.

    Examples:
        >>> patchify(torch.arange(16.0).reshape(1, 1, 4, 4), 2)[0, 1]
        tensor([2., 3., 6., 7.])
    """
    b, c, h, w = x.shape
    if h % patch or w % patch:
        raise ValueError(f"image {h}x{w} is not a multiple of patch {patch}")
    g_h, g_w = h // patch, w // patch
    x = x.reshape(b, c, g_h, patch, g_w, patch).permute(0, 2, 4, 3, 5, 1)
    return x.reshape(b, g_h * g_w, patch * patch * c)


def unpatchify(x: torch.Tensor, patch: int, channels: int) -> torch.Tensor:
    """Inverse of :func:`patchify` for a square grid: ``(B, N, P * P * C)`` -> ``(B, C, S, S)``."""
    b, n, _ = x.shape
    g = int(round(n**0.5))
    if g * g != n:
        raise ValueError(f"{n} patches do not form a square grid")
    x = x.reshape(b, g, g, patch, patch, channels).permute(0, 5, 1, 3, 2, 4)
    return x.reshape(b, channels, g * patch, g * patch)


def depth_target(
    depth: torch.Tensor, patch: int, *, norm: str = "image", max_depth: float = 3.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalised depth patches and their validity (see the module docstring).

    Args:
        depth: ``(B, S, S)`` metres.
        patch: patch side ``P``.
        norm: ``"image"`` | ``"patch"`` | ``"metric"``.
        max_depth: clamp for far readings (metres).

    Returns:
        ``target (B, N, P * P)`` float and ``valid (B, N, P * P)`` bool.

    Examples:
        >>> t, v = depth_target(torch.tensor([[[1.0, 3.0], [0.0, 5.0]]]), 1, norm="metric",
        ...                     max_depth=4.0)
        >>> t.flatten().tolist(), v.flatten().tolist()
        ([0.25, 0.75, 0.0, 1.0], [True, True, False, True])
    """
    if norm not in DEPTH_NORMS:
        raise ValueError(f"unknown mae.depth_norm {norm!r}; expected one of {list(DEPTH_NORMS)}")
    if max_depth <= 0:
        raise ValueError(f"mae.max_depth must be > 0; got {max_depth}")
    valid = torch.isfinite(depth) & (depth > 0)
    d = torch.where(valid, depth.clamp(max=max_depth), torch.zeros_like(depth))
    d, v = patchify(d.unsqueeze(1), patch), patchify(valid.unsqueeze(1).float(), patch)
    if norm == "metric":
        return d / max_depth, v > 0.5
    dims = (1, 2) if norm == "image" else (2,)
    count = v.sum(dims, keepdim=True).clamp(min=1.0)
    mean = (d * v).sum(dims, keepdim=True) / count
    var = (((d - mean) * v) ** 2).sum(dims, keepdim=True) / count
    out = (d - mean) / (var + _EPS).sqrt()
    return out * v, v > 0.5


def rgb_target(pixels: torch.Tensor, patch: int, mean: torch.Tensor,
               std: torch.Tensor) -> torch.Tensor:
    """``(B, S, S, 3)`` uint8 -> backbone-normalised patches ``(B, N, P * P * 3)``."""
    x = pixels.permute(0, 3, 1, 2).float() / 255.0
    x = (x - mean.view(1, 3, 1, 1)) / std.view(1, 3, 1, 1)
    return patchify(x, patch)


def masked_l1(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor,
              mask: torch.Tensor) -> torch.Tensor:
    """Mean absolute error over the valid values of the masked patches.

    Args:
        pred: ``(B, N, K)``.
        target: ``(B, N, K)``.
        valid: ``(B, N, K)`` bool (invalid depth readings weigh nothing).
        mask: ``(B, N)`` bool, ``True`` = masked (only these patches count).

    Returns:
        Scalar; ``0`` when nothing is valid and masked.

    Examples:
        >>> p, t = torch.tensor([[[1.0], [5.0]]]), torch.tensor([[[0.0], [2.0]]])
        >>> masked_l1(p, t, torch.ones(1, 2, 1, dtype=torch.bool), torch.tensor([[True, False]]))
        tensor(1.)
    """
    weight = valid.float() * mask.unsqueeze(-1).float()
    return ((pred - target).abs() * weight).sum() / weight.sum().clamp(min=1.0)


def l1_distillation(student: torch.Tensor, teacher: torch.Tensor) -> torch.Tensor:
    """Mean absolute difference between the adapted and the frozen encoder's tokens.

    Examples:
        >>> l1_distillation(torch.tensor([1.0, -1.0]), torch.tensor([0.0, 1.0]))
        tensor(1.5000)
    """
    if student.shape != teacher.shape:
        raise ValueError(f"student {tuple(student.shape)} vs teacher {tuple(teacher.shape)}")
    return (student - teacher.detach()).abs().mean()
