"""Stage-1 frame datasets: paired RGB, metric depth, affordance and task text on disk.

The task-aware masked autoencoder (Lift3D, Sec. 3.2) trains on single frames, not
trajectories. A frame dataset is a directory like the demonstration datasets
(:mod:`lift3d_rl.data.storage`): memory-mapped TensorDicts written to a temporary
directory and renamed when complete, with ``metadata.json`` holding sha256 checksums::

    <root>/<name>/
        metadata.json      # format "lift3d_rl.frames", source, settings, tasks, counts, files
        train/             # TensorDict.memmap(), batch_size [N]
        val/               # same keys (absent when there are no validation frames)

Keys of a frame (per frame, no batch dimension; :mod:`lift3d_rl.keys`):

========================  ==============  ===================================================
key                       shape / dtype   meaning
========================  ==============  ===================================================
``pixels``                (S, S, 3) uint8 RGB, resized to the backbone's input side ``S``
``depth``                 (S, S) float32  metric z-depth in **metres**; ``<= 0`` or non-finite
                                          = no reading (excluded from the loss)
``affordance`` (optional) (S, S) bool     pixels of the task's objects and the gripper
                                          (simulator ground truth; absent for real data)
``task_index``            (1,) int64      index into ``metadata["tasks"]`` (the task text)
``episode``               (1,) int64      source episode
``frame_index``           (1,) int64      frame index inside its episode
========================  ==============  ===================================================

Sources: :mod:`lift3d_rl.data.frames.sim` renders MetaWorld frames along scripted-expert
rollouts (offline, the default); :mod:`lift3d_rl.data.lerobot.reader` converts a LeRobot
dataset on disk (v2.x or v3.0 layout, read without the ``lerobot`` package).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.data.storage import (
    FORMAT_VERSION,
    DatasetCorruptedError,
    DatasetError,
    DatasetMismatchError,
    load_split_dir,
    read_metadata,
    verify_files,
    write_dataset,
)

__all__ = [
    "FRAMES_FORMAT",
    "FRAME_SOURCES",
    "FrameSet",
    "block_sample",
    "check_frames",
    "frames_signature_hash",
    "load_frames",
    "resize_depth",
    "resize_rgb",
    "write_frames",
]

FRAMES_FORMAT = "lift3d_rl.frames"
REQUIRED_KEYS = (keys.PIXELS, keys.DEPTH, keys.TASK_INDEX)


@dataclass
class FrameSet:
    """One split of a frame dataset, in memory or memory-mapped.

    Attributes:
        data: TensorDict of batch size ``[N]`` with the keys of the module docstring.
        tasks: task descriptions; ``tasks[data["task_index"][i]]`` is frame ``i``'s text.
        meta: the dataset's metadata.
    """

    data: TensorDict
    tasks: list[str]
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.data.batch_size[0])

    def texts(self, index: torch.Tensor | None = None) -> list[str]:
        """Task text of every frame (or of the frames at ``index``)."""
        ti = self.data.get(keys.TASK_INDEX).reshape(-1)
        if index is not None:
            ti = ti[index]
        return [self.tasks[int(i)] for i in ti]


def frames_signature_hash(signature: Mapping[str, Any]) -> str:
    """Eight hex digits identifying a source signature (part of the directory name)."""
    import hashlib

    text = json.dumps(signature, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def _check_split(td: TensorDict, tasks: Sequence[str], name: str) -> None:
    missing = [k for k in REQUIRED_KEYS if k not in td.keys()]
    if missing:
        raise ValueError(f"frame split {name!r} lacks keys {missing}; expected {REQUIRED_KEYS}")
    if td.batch_dims != 1 or td.batch_size[0] == 0:
        raise ValueError(f"frame split {name!r} must have batch size [N > 0]; got {td.batch_size}")
    pixels, depth = td.get(keys.PIXELS), td.get(keys.DEPTH)
    if pixels.dtype != torch.uint8 or pixels.dim() != 4 or pixels.shape[-1] != 3:
        raise ValueError(f"{keys.PIXELS!r} must be (N, H, W, 3) uint8; got "
                         f"{tuple(pixels.shape)} {pixels.dtype}")
    if depth.dtype != torch.float32 or tuple(depth.shape) != tuple(pixels.shape[:3]):
        raise ValueError(f"{keys.DEPTH!r} must be (N, H, W) float32 metres matching the RGB; "
                         f"got {tuple(depth.shape)} {depth.dtype}")
    ti = td.get(keys.TASK_INDEX)
    if ti.numel() and (int(ti.min()) < 0 or int(ti.max()) >= len(tasks)):
        raise ValueError(f"{keys.TASK_INDEX!r} out of range for {len(tasks)} task descriptions")
    if keys.AFFORDANCE in td.keys():
        aff = td.get(keys.AFFORDANCE)
        if aff.dtype != torch.bool or tuple(aff.shape) != tuple(depth.shape):
            raise ValueError(f"{keys.AFFORDANCE!r} must be (N, H, W) bool; got "
                             f"{tuple(aff.shape)} {aff.dtype}")


def write_frames(
    path: str | os.PathLike,
    splits: Mapping[str, TensorDict],
    *,
    tasks: Sequence[str],
    source: str,
    signature: Mapping[str, Any],
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Validate and write a frame dataset atomically (temp directory, then rename).

    Args:
        path: final directory (replaced if it exists).
        splits: ``{"train": td, "val": td}``, each with batch size ``[N]`` and the keys of
            the module docstring.
        tasks: task descriptions indexed by ``task_index``.
        source: ``"metaworld"``, ``"lerobot"``, ...
        signature: settings that determine the content (compared by :func:`check_frames`).
        extra: more JSON metadata (source details, versions).

    Returns:
        ``path`` as a ``Path``.

    Raises:
        ValueError: a split lacks a key, has a wrong dtype/shape or an out-of-range task.
    """
    for name, td in splits.items():
        _check_split(td, tasks, name)
    first = next(iter(splits.values()))
    meta = {
        "format": FRAMES_FORMAT,
        "source": source,
        "signature": dict(signature),
        "tasks": list(tasks),
        "image_size": list(first.get(keys.PIXELS).shape[1:3]),
        "depth_units": "m",
        "splits": {name: {"frames": int(td.batch_size[0])} for name, td in splits.items()},
        "keys": {
            k: {"shape": list(first.get(k).shape[1:]), "dtype": str(first.get(k).dtype)[6:]}
            for k in sorted(first.keys())
        },
        **(dict(extra) if extra else {}),
    }
    return write_dataset(path, {k: v.contiguous() for k, v in splits.items()}, meta)


def check_frames(
    path: str | os.PathLike,
    signature: Mapping[str, Any] | None = None,
    *,
    verify: bool = True,
    command: str | None = None,
) -> dict[str, Any]:
    """Check that ``path`` is a complete, intact frame dataset (with ``signature``).

    Args:
        path: dataset directory.
        signature: settings the dataset must have been built with (``None``: any).
        verify: recompute the sha256 of every file (sizes are always checked).
        command: how to (re)build it, quoted in errors.

    Returns:
        The metadata.

    Raises:
        DatasetNotFoundError: no dataset at ``path``.
        DatasetCorruptedError: a file fails its size or checksum.
        DatasetMismatchError: the dataset was made with other settings.
    """
    path = Path(path)
    # frame datasets hold no state vector: version 1 reads the same
    meta = read_metadata(path, command=command, what="frame dataset",
                         versions=(1, FORMAT_VERSION))
    redo = ("it is derived from its source: set frames.root (or frames.path) to another "
            "directory to build it afresh there; this one is kept"
            + (f" ({command})" if command else ""))
    if meta.get("format") != FRAMES_FORMAT:
        raise DatasetCorruptedError(
            f"{path} is not a frame dataset (format {meta.get('format')!r}); point "
            "frames.root elsewhere"
        )
    if signature is not None and meta.get("signature") != json.loads(
        json.dumps(dict(signature), default=str)
    ):
        stored = meta.get("signature", {})
        diffs = [f"{k}: dataset has {stored.get(k)!r}, requested {v!r}"
                 for k, v in signature.items() if stored.get(k) != v]
        raise DatasetMismatchError(f"frame dataset {path} was built with other settings: "
                                   f"{'; '.join(diffs) or 'signature differs'}; {redo}")
    verify_files(path, meta, verify=verify, redo=redo)
    return meta


def load_frames(
    path: str | os.PathLike,
    split: str = "train",
    *,
    signature: Mapping[str, Any] | None = None,
    in_memory: bool = True,
    verify: bool = True,
) -> FrameSet:
    """Load one split of a frame dataset.

    Args:
        path: dataset directory.
        split: ``"train"`` or ``"val"``.
        signature: see :func:`check_frames`.
        in_memory: copy into RAM (default) instead of keeping read-only memory maps.
        verify: check the checksums first.

    Raises:
        DatasetError: missing, incomplete, mismatching or corrupted (the message says
            what to do); or the split is empty.
    """
    meta = check_frames(path, signature, verify=verify)
    info = meta.get("splits", {}).get(split)
    if not info:
        raise DatasetError(f"frame dataset {path} has no {split!r} split")
    td = load_split_dir(path, split)
    if td.batch_size != torch.Size([info["frames"]]):
        raise DatasetCorruptedError(f"split {split!r} of {path} has {tuple(td.batch_size)} "
                                    f"frames, metadata says {info['frames']}")
    return FrameSet(td.clone() if in_memory else td, list(meta["tasks"]), meta)


def block_sample(length: int, every: int, rng: np.random.Generator) -> np.ndarray:
    """One random index from every block of ``every`` consecutive frames (paper: 1 in 9).

    Args:
        length: frames in the episode.
        every: block length ``k`` (``1`` keeps every frame).
        rng: the episode's seeded generator.

    Returns:
        Sorted int64 indices, one per (possibly partial, trailing) block.

    Examples:
        >>> block_sample(20, 9, np.random.default_rng(0)).tolist()
        [7, 14, 18]
    """
    if every < 1:
        raise ValueError(f"frames.every must be >= 1; got {every}")
    starts = np.arange(0, length, every)
    sizes = np.minimum(every, length - starts)
    return (starts + (rng.random(len(starts)) * sizes).astype(np.int64)).astype(np.int64)


def _square_crop(x: torch.Tensor) -> torch.Tensor:
    """Centre-crop ``(..., H, W)`` to ``(..., s, s)`` with ``s = min(H, W)``."""
    h, w = x.shape[-2:]
    s = min(h, w)
    top, left = (h - s) // 2, (w - s) // 2
    return x[..., top : top + s, left : left + s]


def resize_rgb(rgb: torch.Tensor, size: int, *, crop: bool = True) -> torch.Tensor:
    """``(N, H, W, 3)`` uint8 -> ``(N, size, size, 3)`` uint8 (centre crop, antialiased bilinear).

    Examples:
        >>> resize_rgb(torch.zeros(2, 48, 64, 3, dtype=torch.uint8), 32).shape
        torch.Size([2, 32, 32, 3])
    """
    x = rgb.permute(0, 3, 1, 2).float()
    x = _square_crop(x) if crop else x
    if tuple(x.shape[-2:]) != (size, size):
        x = F.interpolate(x, size=(size, size), mode="bilinear", antialias=True,
                          align_corners=False)
    return x.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous()


def resize_depth(depth: torch.Tensor, size: int, *, crop: bool = True) -> torch.Tensor:
    """``(N, H, W)`` metres -> ``(N, size, size)`` by nearest neighbour (no mixed edges).

    Averaging depth across an object boundary invents points floating between the object
    and the background, so depth (and masks) are resized by nearest neighbour.

    Examples:
        >>> resize_depth(torch.ones(1, 48, 64), 16).shape
        torch.Size([1, 16, 16])
    """
    x = depth.unsqueeze(1).float()
    x = _square_crop(x) if crop else x
    if tuple(x.shape[-2:]) != (size, size):
        x = F.interpolate(x, size=(size, size), mode="nearest-exact")
    return x[:, 0].contiguous()


FRAME_SOURCES = ("metaworld", "lerobot", "path")
