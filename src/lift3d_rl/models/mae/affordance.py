"""Per-patch affordance scores of a frame set, from one of three sources.

* ``sim``: the simulator's ground-truth mask of the task objects and the gripper, stored
  with the frames (``affordance``, :mod:`lift3d_rl.data.frames.sim`). A patch's score is
  the fraction of its pixels on those bodies; default threshold 0.05 (a patch with at
  least 5 % of task-object pixels is task-related: with 32-px patches a button or a puck
  rarely fills half a patch, so the paper's 0.5, meant for CLIP's smooth maps, would
  miss them).
* ``clip``: CLIP's text-conditioned attention (:class:`~lift3d_rl.models.mae.clip.ClipAttention`),
  computed once per frame before training, bilinearly resized to the image and averaged
  per patch; the paper's threshold 0.5.
* ``random``: no affordance patch; masking is plain MAE random masking (Table 2's
  baseline).
"""

from __future__ import annotations

import torch

from lift3d_rl import keys
from lift3d_rl.config import AffordanceConfig
from lift3d_rl.data.frames.store import FrameSet
from lift3d_rl.models.mae.clip import ClipAttention
from lift3d_rl.models.mae.masking import patch_scores

__all__ = ["AFFORDANCE_SOURCES", "DEFAULT_THRESHOLDS", "affordance_scores", "threshold"]

AFFORDANCE_SOURCES = ("sim", "clip", "random")
DEFAULT_THRESHOLDS = {"sim": 0.05, "clip": 0.5, "random": 0.5}


def _check(cfg: AffordanceConfig) -> None:
    if cfg.source not in AFFORDANCE_SOURCES:
        raise ValueError(f"unknown affordance.source {cfg.source!r}; expected one of "
                         f"{list(AFFORDANCE_SOURCES)}")


def threshold(cfg: AffordanceConfig) -> float:
    """``cfg.threshold``, or the source's default when it is ``None``."""
    _check(cfg)
    return DEFAULT_THRESHOLDS[cfg.source] if cfg.threshold is None else float(cfg.threshold)


def affordance_scores(frames: FrameSet, cfg: AffordanceConfig, *, image_size: int,
                      patch_size: int, chunk: int = 256) -> torch.Tensor:
    """``(N, num_patches)`` float scores in [0, 1] for every frame of ``frames``.

    Args:
        frames: the frames (``pixels``; ``affordance`` for ``sim``).
        cfg: the ``affordance`` config section.
        image_size: the frames' side.
        patch_size: the backbone's patch side.
        chunk: frames per step (bounds memory).

    Raises:
        ValueError: ``sim`` on frames without a stored mask (real data: use ``clip``).
    """
    _check(cfg)
    n, grid = len(frames), image_size // patch_size
    if cfg.source == "random":
        return torch.zeros(n, grid * grid)
    if cfg.source == "sim":
        if keys.AFFORDANCE not in frames.data.keys():
            raise ValueError(
                "affordance.source=sim needs the simulator's mask (key 'affordance'), which "
                f"these frames ({frames.meta.get('source', '?')}) do not have; use "
                "affordance.source=clip (or random)"
            )
        masks = frames.data.get(keys.AFFORDANCE)
        return torch.cat([patch_scores(masks[i : i + chunk], image_size, patch_size)
                          for i in range(0, n, chunk)])
    clip = ClipAttention.from_pretrained(cfg.clip_model)
    texts = [cfg.prompt.format(task=t) for t in frames.texts()]
    pixels = frames.data.get(keys.PIXELS)
    out = []
    from tqdm.auto import tqdm

    for i in tqdm(range(0, n, cfg.batch_size), desc="CLIP affordance", leave=False):
        maps = clip(pixels[i : i + cfg.batch_size], texts[i : i + cfg.batch_size])
        out.append(patch_scores(maps, image_size, patch_size))
    return torch.cat(out)
