"""Affordance-guided patch masking (Lift3D Sec. 3.2).

The paper: an affordance map (CLIP attention for the task text) is resized bilinearly to
the image, each patch's score is the mean of its pixels, patches with a score above
``theta = 0.5`` are task-related **affordance** patches and are all masked; background
patches are then masked at random until the mask ratio ``r = 75 %`` is reached.

Rules this module fixes (the paper is silent):

* The number of masked patches is exactly ``M = round(r * N)`` for every frame, so every
  frame of a batch keeps the same number ``N - M`` of visible tokens (the encoder runs on
  a dense ``(B, N - M, D)`` batch, as in MAE).
* **More affordance patches than M** (a close-up of the object): the ``M`` affordance
  patches with the highest scores are masked and the remaining affordance patches stay
  visible; ties are broken at random. The ratio stays exact, and the encoder still sees
  part of the object, which it needs to infer the geometry of the rest.
* Background patches are chosen uniformly at random (seeded ``torch.Generator``); with no
  affordance patch (``affordance.source=random``) this is plain MAE random masking.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["affordance_mask", "mask_count", "patch_scores", "split_indices"]


def patch_scores(pixel_map: torch.Tensor, image_size: int, patch_size: int) -> torch.Tensor:
    """Per-patch mean of a pixel-level affordance map.

    The map is first resized bilinearly to the image (the paper's step for CLIP's coarse
    attention; a map already at image resolution is used as it is).

    Args:
        pixel_map: ``(B, h, w)`` float in [0, 1] (or bool), any resolution.
        image_size: square image side ``S`` the patches tile.
        patch_size: patch side ``P`` (``S % P == 0``).

    Returns:
        ``(B, (S / P) ** 2)`` float scores in [0, 1], patches in row-major order.

    Examples:
        >>> m = torch.zeros(1, 4, 4); m[0, :2, :2] = 1.0
        >>> patch_scores(m, 4, 2)
        tensor([[1., 0., 0., 0.]])
    """
    if image_size % patch_size:
        raise ValueError(f"image size {image_size} is not a multiple of patch {patch_size}")
    x = pixel_map.float().unsqueeze(1)
    if tuple(x.shape[-2:]) != (image_size, image_size):
        x = F.interpolate(x, size=(image_size, image_size), mode="bilinear", align_corners=False)
    return F.avg_pool2d(x, patch_size).flatten(1)


def mask_count(num_patches: int, ratio: float) -> int:
    """``M = round(ratio * N)``, at least 1 masked and 1 visible patch.

    Raises:
        ValueError: ``ratio`` outside ``(0, 1)``.
    """
    if not 0.0 < ratio < 1.0:
        raise ValueError(f"mae.mask_ratio must be in (0, 1); got {ratio}")
    return min(max(int(round(ratio * num_patches)), 1), num_patches - 1)


def affordance_mask(
    scores: torch.Tensor,
    ratio: float = 0.75,
    threshold: float = 0.5,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Mask affordance patches first, then random background patches, to exactly ``ratio``.

    Args:
        scores: ``(B, N)`` patch scores in [0, 1] (:func:`patch_scores`); all zeros gives
            plain random masking.
        ratio: mask ratio ``r``.
        threshold: a patch with ``score > threshold`` is an affordance patch.
        generator: seeds the random choices (background patches, ties).

    Returns:
        ``(B, N)`` bool, ``True`` = masked; exactly :func:`mask_count` per row.

    Examples:
        >>> s = torch.tensor([[0.9, 0.0, 0.0, 0.0]])
        >>> m = affordance_mask(s, ratio=0.5, generator=torch.Generator().manual_seed(0))
        >>> bool(m[0, 0]), int(m.sum())
        (True, 2)
    """
    b, n = scores.shape
    m = mask_count(n, ratio)
    noise = torch.rand(b, n, generator=generator, device="cpu").to(scores.device)
    affordance = scores > threshold
    # Affordance patches rank above every background patch (key >= 1) and among themselves
    # by score; the uniform noise orders the background and breaks ties at random.
    key = torch.where(affordance, 1.0 + scores.float(), torch.zeros_like(noise))
    order = torch.argsort(noise, dim=1)  # a random permutation ...
    ranked = torch.argsort(key.gather(1, order), dim=1, descending=True, stable=True)
    chosen = order.gather(1, ranked[:, :m])  # ... stably re-sorted by key: ties stay random
    mask = torch.zeros(b, n, dtype=torch.bool, device=scores.device)
    return mask.scatter_(1, chosen, True)


def split_indices(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Indices of the visible and masked patches of each row, in increasing order.

    Args:
        mask: ``(B, N)`` bool with the same number of ``True`` per row.

    Returns:
        ``visible (B, N - M)`` and ``masked (B, M)`` int64.
    """
    counts = mask.sum(1)
    if bool((counts != counts[0]).any()):
        raise ValueError("every row of the mask must mask the same number of patches")
    m = int(counts[0])
    order = torch.argsort(mask.to(torch.int8), dim=1, stable=True)  # visible first, in order
    return order[:, : mask.shape[1] - m], order[:, mask.shape[1] - m :]
