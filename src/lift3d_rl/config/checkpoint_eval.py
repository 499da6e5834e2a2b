"""Evaluating a saved checkpoint (``recipes/eval_metaworld.py``, ``recipes/conf/eval.yaml``,
:func:`lift3d_rl.training.evaluate_checkpoint.evaluate_checkpoint`).

:class:`EnvOverrides` has every :class:`~lift3d_rl.config.EnvConfig` field, each optional
with ``None`` meaning "the checkpoint's value". It is written out (not generated from
``EnvConfig``) so type checkers and readers see it; ``tests/test_config.py`` keeps the two
in sync (same names, same order, the same types made optional).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from lift3d_rl.config.evaluation import EvalConfig


@dataclass
class EnvOverrides:
    """Every :class:`~lift3d_rl.config.EnvConfig` field, ``None`` = the checkpoint's value
    (``env.camera=corner2`` on the command line sets one)."""

    suite: str | None = None
    task: Any = None  # a task name or a list of names, as EnvConfig.task
    camera: Any = None  # a camera name or a list of names, as EnvConfig.camera
    image_size: int | None = None
    num_points: int | None = None
    max_episode_steps: int | None = None
    crop_low: list[float] | None = None
    crop_high: list[float] | None = None
    point_rgb: bool | None = None
    render_rgb: bool | None = None
    fast_rgb: bool | None = None
    keep_depth: bool | None = None
    robot_state_indices: list[int] | None = None
    terminate_on_success: bool | None = None
    device: str | None = None


@dataclass
class EvalRunConfig:
    """Schema of ``recipes/conf/eval.yaml``."""

    checkpoint: str = "???"  # a ``last.pt`` / ``best.pt``, or a run directory (its best.pt)
    env: EnvOverrides = field(default_factory=EnvOverrides)
    eval: EvalConfig = field(default_factory=EvalConfig)
    device: str = "cpu"
    # a JSON path, or a directory (existing, or ending in "/") that receives
    # <ckpt>_<task>_<camera>_<time>.json; default: <run dir>/eval/
    output: str | None = None
