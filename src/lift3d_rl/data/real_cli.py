"""The importers' shared command line: options, settings, calibration, the summary line.

:func:`run_importer` adds the shared options (:func:`add_common_args`) to an importer's
parser, turns them into :class:`~lift3d_rl.data.real_episodes.ImportSettings`
(:func:`settings_from_args`), runs the importer and prints the dataset's line
(:func:`describe`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from lift3d_rl.data.actions import ActionLayout
from lift3d_rl.data.calibration import Calibration, load_calibration
from lift3d_rl.data.real_episodes import ImportSettings
from lift3d_rl.data.storage import read_metadata

__all__ = ["add_common_args", "describe", "resolve_calibration", "run_importer",
           "settings_from_args"]


def describe(meta: dict[str, Any]) -> str:
    """One line about an imported dataset (for the command lines and logs)."""
    parts = [f"{meta['task']} [{meta['camera']}, frame {meta['frame']}]"]
    for name, info in meta.get("splits", {}).items():
        parts.append(f"{name}: {info['episodes']} episodes / {info['steps']} steps")
    parts.append(f"actions {meta['actions']['names']}")
    return "; ".join(parts)


def settings_from_args(args: Any) -> ImportSettings:
    """:class:`ImportSettings` from the importers' shared command-line options."""
    layout = ActionLayout(rotation=args.action_rotation, euler_order=args.euler_order,
                          degrees=args.degrees, gripper=not args.no_gripper,
                          mode=args.action_mode, position_scale=args.position_scale)
    return ImportSettings(num_points=args.num_points, crop_low=args.crop_low,
                          crop_high=args.crop_high, actions=layout,
                          normalization=args.normalization, val_episodes=args.val_episodes,
                          val_fraction=args.val_fraction, seed=args.seed,
                          store_depth=args.store_depth, store_pixels=args.store_pixels,
                          task=args.task)


def add_common_args(p: Any) -> None:
    """The importers' shared options (points, crop, actions, split, output)."""
    p.add_argument("--out", required=True, help="dataset directory to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.add_argument("--num-points", type=int, default=1024)
    p.add_argument("--crop-low", type=float, nargs=3, metavar=("X", "Y", "Z"))
    p.add_argument("--crop-high", type=float, nargs=3, metavar=("X", "Y", "Z"))
    p.add_argument("--action-rotation", default="none",
                   help="recorded rotation: none | quat_xyzw | quat_wxyz | euler | rotvec | "
                        "matrix | rot6d (columns: position 3, rotation, gripper 1)")
    p.add_argument("--euler-order", default="xyz")
    p.add_argument("--degrees", action="store_true", help="Euler angles/rotvec in degrees")
    p.add_argument("--no-gripper", action="store_true", help="no gripper column")
    p.add_argument("--action-mode", default="absolute", choices=["absolute", "delta"])
    p.add_argument("--position-scale", type=float, default=1.0,
                   help="metres per recorded position unit (0.001: millimetres)")
    p.add_argument("--normalization", default="zscore", choices=["zscore", "minmax", "none"])
    p.add_argument("--val-episodes", type=int)
    p.add_argument("--val-fraction", type=float, default=0.1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--store-depth", action="store_true")
    p.add_argument("--store-pixels", action="store_true")
    p.add_argument("--task", help="dataset name (default: the recorded task text)")


def resolve_calibration(calibration: str | os.PathLike | Calibration | None,
                        dataset: str | os.PathLike) -> Calibration | None:
    """The importers' ``calibration`` argument as a :class:`Calibration` (None stays None).

    Args:
        calibration: a calibration file (YAML/JSON), an already loaded one, or None.
        dataset: the recording it calibrates (its relative paths and messages).
    """
    if calibration is None or isinstance(calibration, Calibration):
        return calibration
    return load_calibration(calibration, dataset=dataset)


def run_importer(p: Any, argv: Sequence[str] | None,
                 run: Callable[[Any, ImportSettings], Path]) -> Path:
    """An importer's command line: its own options on ``p`` plus the shared ones
    (:func:`add_common_args`), then ``run(args, settings)``; prints the dataset's line."""
    add_common_args(p)
    args = p.parse_args(argv)
    out = run(args, settings_from_args(args))
    print(f"{out}: {describe(read_metadata(out))}")
    return out
