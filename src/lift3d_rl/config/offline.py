"""Behaviour cloning on an imported recording, without a simulator (``recipes/bc_offline.py``,
:mod:`lift3d_rl.training.offline`)."""

from __future__ import annotations

from dataclasses import dataclass

from lift3d_rl.config.train import BCConfig


@dataclass
class OfflineBCConfig(BCConfig):
    """:class:`~lift3d_rl.config.BCConfig` plus what training on a recording needs.

    ``env`` is filled in from the dataset (its points and workspace box); ``data`` and
    ``eval`` rollouts are unused.
    """

    dataset: str | None = None  # an imported dataset (python -m lift3d_rl.data.import_*)
    normalize_actions: bool = True  # train on actions normalised with the dataset's stats
    rotation_loss: bool = False  # 6-D rotations: chordal SO(3) loss instead of their MSE
    rotation_weight: float = 1.0
    replay_episodes: int = 2  # held-out episodes in replay.png
    verify: bool = True  # check the dataset's sha256 checksums first
