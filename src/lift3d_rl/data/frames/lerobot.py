"""Stage-1 frames from a LeRobot dataset on disk (read by :mod:`lift3d_rl.data.lerobot.reader`).

From each episode one random frame of every block of ``every`` is kept (seeded), RGB is
centre-cropped and resized to ``image_size`` (antialiased bilinear) and depth by nearest
neighbour. A seeded subset of episodes (``val_fraction``) forms the validation split. The
task text is each frame's ``task_index`` entry of the task table.

Command line (``lift3d-frames-lerobot``, or ``python -m lift3d_rl.data.frames.lerobot``; training
converts on first use by itself)::

    lift3d-frames-lerobot /data/my_lerobot_set --root data/frames \\
        --depth-key observation.images.depth --depth-scale 0.001 --every 9 --image-size 224
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from lift3d_rl import console, keys
from lift3d_rl.config import FramesConfig
from lift3d_rl.data.frames.store import (
    block_sample,
    check_frames,
    frames_signature_hash,
    resize_depth,
    resize_rgb,
    write_frames,
)
from lift3d_rl.data.lerobot.depth import DEPTH_UNITS
from lift3d_rl.data.lerobot.reader import LeRobotLayout
from lift3d_rl.data.storage import DatasetError, DatasetMismatchError
from lift3d_rl.disk import DiskFullError

__all__ = ["convert_lerobot", "ensure_lerobot_frames", "lerobot_frames_dir", "lerobot_signature"]

log = logging.getLogger(__name__)


def lerobot_signature(cfg: Any) -> dict[str, Any]:
    """What determines a converted dataset: the source and the conversion settings."""
    import hashlib

    root = Path(cfg.path).resolve()
    info = (root / "meta" / "info.json").read_bytes()
    return {"source": "lerobot", "path": str(root), "info_sha256": hashlib.sha256(info).hexdigest(),
            "rgb_key": cfg.rgb_key, "depth_key": cfg.depth_key, "depth_scale": cfg.depth_scale,
            "image_size": cfg.image_size, "every": cfg.every, "val_fraction": cfg.val_fraction,
            "seed_start": cfg.seed_start}


def _episode_frames(layout: LeRobotLayout, episode: dict[str, Any], rgb_key: str,
                    depth_key: str, cfg: Any, rng: np.random.Generator) -> TensorDict:
    visual = {rgb_key, depth_key}
    columns = ["timestamp", "frame_index", "task_index"] + [
        k for k in visual if layout.features[k].get("dtype") != "video"]
    rows = layout.episode_rows(episode, columns)
    n = len(rows["frame_index"])
    idx = block_sample(n, cfg.every, rng)
    rgb = torch.from_numpy(layout.decode(episode, rgb_key, rows, idx, depth=False))
    raw = layout.decode(episode, depth_key, rows, idx, depth=True).astype(np.float32)
    depth = torch.from_numpy(raw * np.float32(cfg.depth_scale))
    if rgb.shape[1:3] != depth.shape[1:3]:
        raise DatasetError(f"{rgb_key} frames are {tuple(rgb.shape[1:3])} but {depth_key} "
                           f"frames are {tuple(depth.shape[1:3])}; they must be aligned")
    k = len(idx)
    return TensorDict({
        keys.PIXELS: resize_rgb(rgb, cfg.image_size),
        keys.DEPTH: resize_depth(depth, cfg.image_size),
        keys.TASK_INDEX: torch.tensor([rows["task_index"][i] for i in idx]).reshape(k, 1),
        keys.EPISODE: torch.full((k, 1), int(episode["episode_index"]), dtype=torch.int64),
        keys.FRAME_INDEX: torch.tensor([rows["frame_index"][i] for i in idx]).reshape(k, 1),
    }, batch_size=[k])


def convert_lerobot(cfg: Any, dst: str | Path, *, progress: bool = True) -> Path:
    """Convert the LeRobot dataset at ``cfg.path`` into a frame dataset at ``dst``.

    Args:
        cfg: a :class:`~lift3d_rl.config.FramesConfig` (``path``, ``rgb_key``,
            ``depth_key``, ``depth_scale``, ``image_size``, ``every``, ``val_fraction``,
            ``seed_start``).
        dst: the frame dataset directory to write (atomically).
    """
    from tqdm.auto import tqdm

    if cfg.depth_scale <= 0 or not 0 <= cfg.val_fraction < 1:
        raise ValueError("need frames.depth_scale > 0 and 0 <= frames.val_fraction < 1")
    layout = LeRobotLayout(cfg.path)
    rgb_key = layout.feature_key(cfg.rgb_key, "rgb")
    depth_key = layout.feature_key(cfg.depth_key, "depth")
    unit = layout.depth_encoding(depth_key).unit
    # "mm" may really be a device unit such as an L515's 0.25 mm (LeRobot never asks the
    # camera), so any millimetre-sized scale is accepted for it
    if (unit == "m" and cfg.depth_scale != 1.0) or (unit == "mm" and cfg.depth_scale >= 0.01):
        raise DatasetError(f"{layout.info_path}: {depth_key} records depth_unit {unit!r} but "
                           f"frames.depth_scale is {cfg.depth_scale} metres per unit; set "
                           f"frames.depth_scale={DEPTH_UNITS[unit]} (--depth-scale)")
    task_table = layout.tasks()
    episodes = layout.episodes()
    rng = np.random.default_rng(cfg.seed_start)
    n_val = int(round(cfg.val_fraction * len(episodes))) if len(episodes) > 1 else 0
    val_ids = set(rng.permutation(len(episodes))[:n_val].tolist())
    splits: dict[str, list[TensorDict]] = {"train": [], "val": []}
    for i, episode in enumerate(tqdm(episodes, desc="convert LeRobot", disable=not progress)):
        ep_rng = np.random.default_rng([cfg.seed_start, int(episode["episode_index"])])
        td = _episode_frames(layout, episode, rgb_key, depth_key, cfg, ep_rng)
        splits["val" if i in val_ids else "train"].append(td)
    order = sorted(task_table)
    remap = torch.full((max(order) + 1,), -1, dtype=torch.int64)
    remap[torch.tensor(order)] = torch.arange(len(order))
    out = {}
    for name, tds in splits.items():
        if tds:
            td = TensorDict.cat(tds, 0)
            td.set(keys.TASK_INDEX, remap[td.get(keys.TASK_INDEX).long()])
            out[name] = td
    return write_frames(
        dst, out, tasks=[task_table[i] for i in order], source="lerobot",
        signature=lerobot_signature(cfg),
        extra={"lerobot_version": layout.version, "rgb_key": rgb_key, "depth_key": depth_key,
               "fps": layout.fps, "episodes": len(episodes), "val_episodes": n_val},
    )


def lerobot_frames_dir(cfg: Any) -> Path:
    """``<frames.root>/lerobot_<name>_<S>px_<hash of the signature>``."""
    name = Path(cfg.path).resolve().name
    digest = frames_signature_hash(lerobot_signature(cfg))
    return Path(cfg.root) / f"lerobot_{name}_{cfg.image_size}px_{digest}"


def ensure_lerobot_frames(cfg: Any, *, overwrite: bool = False, progress: bool = True) -> Path:
    """The converted frames of ``cfg.path``, converting them first if missing."""
    LeRobotLayout(cfg.path)  # fails early and clearly on a directory that is not LeRobot's
    path = lerobot_frames_dir(cfg)
    if not overwrite and path.exists():
        try:
            check_frames(path, lerobot_signature(cfg), verify=False)
            return path
        except DatasetMismatchError:
            raise
        except DatasetError:
            log.warning("frame dataset %s is incomplete or corrupted; converting again", path)
    return convert_lerobot(cfg, path, progress=progress)


def main(argv: Sequence[str] | None = None) -> int:
    """``lift3d-frames-lerobot SRC [options]``: convert (unless converted) and print the path."""
    p = console.command_parser("lift3d-frames-lerobot", "lift3d_rl.data.frames.lerobot",
                   "Convert a LeRobot dataset into stage-1 frames.")
    p.add_argument("path", help="LeRobot dataset directory (holds meta/info.json)")
    p.add_argument("--root", default="data/frames", help="where frame datasets are written")
    p.add_argument("--rgb-key")
    p.add_argument("--depth-key")
    p.add_argument("--depth-scale", type=float, default=1.0, help="metres per depth unit")
    p.add_argument("--every", type=int, default=9, help="keep 1 random frame in every k")
    p.add_argument("--image-size", type=int, default=224)
    p.add_argument("--val-fraction", type=float, default=0.1)
    p.add_argument("--seed", type=int, default=200_000)
    a = p.parse_args(argv)
    cfg = FramesConfig(source="lerobot", path=a.path, root=a.root, rgb_key=a.rgb_key,
                       depth_key=a.depth_key, depth_scale=a.depth_scale, every=a.every,
                       image_size=a.image_size, val_fraction=a.val_fraction, seed_start=a.seed)
    try:
        out = ensure_lerobot_frames(cfg)
    except (DatasetError, DiskFullError, ImportError) as err:  # not a dataset; no pyarrow
        return console.fail(err)
    console.emit(str(out))
    return console.OK


if __name__ == "__main__":
    raise SystemExit(main())
