"""Stage-1 frames from any source: the dispatcher above the frame sources.

:mod:`lift3d_rl.data.frames.store` is the frame-dataset format (write, check, load) that every
source writes; :mod:`~lift3d_rl.data.frames.sim` (rendered MetaWorld episodes) and
:mod:`~lift3d_rl.data.lerobot.reader` (LeRobot datasets on disk) are the sources; this
module picks one from ``frames.source``, so no source imports another.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lift3d_rl.data.frames.lerobot import ensure_lerobot_frames
from lift3d_rl.data.frames.sim import ensure_sim_frames
from lift3d_rl.data.frames.store import FRAME_SOURCES, check_frames

__all__ = ["ensure_frames"]


def ensure_frames(cfg: Any, *, progress: bool = True) -> Path:
    """The frame dataset ``cfg`` (a :class:`~lift3d_rl.config.FramesConfig`) describes.

    ``metaworld`` renders it if missing (:func:`~lift3d_rl.data.frames.sim.ensure_sim_frames`),
    ``lerobot`` converts ``cfg.path`` once
    (:func:`~lift3d_rl.data.frames.lerobot.ensure_lerobot_frames`), ``path`` checks the
    frame dataset at ``cfg.path``.

    Raises:
        ValueError: unknown source, or ``path``/``lerobot`` without ``frames.path``.
    """
    if cfg.source not in FRAME_SOURCES:
        raise ValueError(f"unknown frames.source {cfg.source!r}; expected one of "
                         f"{list(FRAME_SOURCES)}")
    if cfg.source == "metaworld":
        return ensure_sim_frames(cfg, progress=progress)
    if not cfg.path:
        raise ValueError(f"frames.source={cfg.source} needs frames.path=<directory>")
    if cfg.source == "lerobot":
        return ensure_lerobot_frames(cfg, progress=progress)
    check_frames(cfg.path, verify=False)
    return Path(cfg.path)
