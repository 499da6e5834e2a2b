"""The importers' shared command line: options, settings, calibration, the summary line.

:func:`run_importer` adds the shared options (:func:`add_common_args`) to an importer's
parser, turns them into :class:`~lift3d_rl.data.recordings.episodes.ImportSettings`
(:func:`settings_from_args`), runs the importer and prints the dataset's line
(:func:`describe`): the tools' convention of :mod:`lift3d_rl.console`. Values that cannot
be right (a scale of 0, a negative count, a fraction outside [0, 1)) are refused by
argparse; a user error raised by the importer (a bad recording, calibration or ``--out``)
prints one ``error: ...`` line and the status is 2, while a bug keeps its traceback.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from lift3d_rl import console
from lift3d_rl.cameras import CalibrationError, CameraRig
from lift3d_rl.data.recordings.actions import ActionLayout
from lift3d_rl.data.recordings.episodes import ImportSettings
from lift3d_rl.data.storage import DatasetError, read_metadata
from lift3d_rl.disk import DiskFullError

__all__ = ["USER_ERRORS", "add_common_args", "describe", "fraction", "non_negative_int",
           "positive_float", "positive_int", "resolve_calibration", "run_importer",
           "settings_from_args"]

# What an importer raises for a bad recording, calibration, option or output (not a bug).
USER_ERRORS = (CalibrationError, DatasetError, FileExistsError, DiskFullError, ImportError)


def _number(text: str, kind: type) -> Any:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number; got {text!r}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number; got {text!r}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (a scale: 0 or a negative one cannot be right)."""
    value = _number(text, float)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0; got {text} (0.001: millimetres)")
    return float(value)


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = _number(text, int)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1; got {text}")
    return int(value)


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    value = _number(text, int)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (a number of episodes); got {text}")
    return int(value)


def fraction(text: str) -> float:
    """argparse type: a fraction in [0, 1)."""
    value = _number(text, float)
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f"must be in [0, 1) (0.1: hold out a tenth of the "
                                         f"episodes); got {text}")
    return float(value)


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
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out, if it is a dataset written by lift3d_rl "
                        "(anything else is never deleted)")
    p.add_argument("--num-points", type=positive_int, default=1024)
    p.add_argument("--crop-low", type=float, nargs=3, metavar=("X", "Y", "Z"))
    p.add_argument("--crop-high", type=float, nargs=3, metavar=("X", "Y", "Z"))
    p.add_argument("--action-rotation", default="none",
                   help="recorded rotation: none | quat_xyzw | quat_wxyz | euler | rotvec | "
                        "matrix | rot6d (columns: position 3, rotation, gripper 1)")
    p.add_argument("--euler-order", default="xyz")
    p.add_argument("--degrees", action="store_true", help="Euler angles/rotvec in degrees")
    p.add_argument("--no-gripper", action="store_true", help="no gripper column")
    p.add_argument("--action-mode", default="absolute", choices=["absolute", "delta"])
    p.add_argument("--position-scale", type=positive_float, default=1.0,
                   help="metres per recorded position unit (0.001: millimetres)")
    p.add_argument("--normalization", default="zscore", choices=["zscore", "minmax", "none"])
    p.add_argument("--val-episodes", type=non_negative_int,
                   help="episodes held out for validation (default: --val-fraction)")
    p.add_argument("--val-fraction", type=fraction, default=0.1,
                   help="fraction of episodes held out, in [0, 1) (default 0.1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--store-depth", action="store_true")
    p.add_argument("--store-pixels", action="store_true")
    p.add_argument("--task", help="dataset name (default: the recorded task text)")


def resolve_calibration(calibration: str | os.PathLike | CameraRig | None,
                        dataset: str | os.PathLike) -> CameraRig | None:
    """The importers' ``calibration`` argument as a :class:`CameraRig` (None stays None).

    Args:
        calibration: a calibration file (YAML/JSON), an already loaded one, or None.
        dataset: the recording it calibrates (its relative paths and messages).
    """
    if calibration is None or isinstance(calibration, CameraRig):
        return calibration
    return CameraRig.load(calibration, dataset=dataset)


def run_importer(p: argparse.ArgumentParser, argv: Sequence[str] | None,
                 run: Callable[[Any, ImportSettings], Path]) -> int:
    """An importer's ``main``: its own options on ``p`` plus the shared ones
    (:func:`add_common_args`), then ``run(args, settings)``; prints the dataset's line and
    returns the exit status (:mod:`lift3d_rl.console`)."""
    add_common_args(p)
    args = p.parse_args(argv)
    try:
        settings = settings_from_args(args)
    except ValueError as err:  # an unknown rotation, Euler order, ...
        return console.fail(err)
    try:
        out = run(args, settings)
    except USER_ERRORS as err:
        return console.fail(err)
    console.emit(f"{out}: {describe(read_metadata(out))}")
    return console.OK
