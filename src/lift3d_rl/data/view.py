"""Look at a demonstration dataset's episodes: a PNG sheet, an MP4, PLY clouds, or rerun.

What ``recipes/visualize.py`` runs. For one episode of a split it writes

* ``episode<E>.png``: a few frames, each as the camera image (when the dataset stored
  ``pixels``) next to the point cloud from a three-quarter and a top view, coloured by
  height, and the episode's actions and robot state over time below;
* ``episode<E>.mp4``: every step, camera image | point cloud (as the evaluation videos);
* ``episode<E>_t<step>.ply``: the clouds of those frames (per-point RGB when stored,
  else height colours), for MeshLab / CloudCompare / Open3D / Blender;

and with ``rerun`` (``pip install 'lift3d_rl[viz]'``, the viewer LeRobot uses) streams
the whole episode to the rerun viewer (or an ``.rrd`` file): cloud, image, actions.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from lift3d_rl import keys
from lift3d_rl.atomic import atomic_path
from lift3d_rl.config import DataConfig, EnvConfig
from lift3d_rl.data.signature import dataset_dir
from lift3d_rl.data.storage import METADATA_FILE as METADATA
from lift3d_rl.data.storage import (
    REMAKE_ADVICE,
    DatasetCorruptedError,
    load_split_dir,
    verify_files,
)
from lift3d_rl.viz import (
    cloud_bounds,
    depth_image,
    height_colours,
    render_point_cloud,
    side_by_side,
    write_mp4,
    write_ply,
)


def resolve_dataset(path: str | os.PathLike, split: str = "train",
                    task: str | None = None) -> tuple[Path, str]:
    """``(dataset directory, split)`` for a dataset, one of its splits, or a run directory.

    A run directory (``config.yaml``) points to the dataset it trained on
    (``data.root`` + the env settings; ``task`` picks one of a multi-task run's tasks).

    Raises:
        FileNotFoundError: naming what was looked for and the collect command's recipe.
    """
    p = Path(path)
    if (p / METADATA).is_file():
        return p, split
    if (p.parent / METADATA).is_file() and p.is_dir():
        return p.parent, p.name
    if (p / "config.yaml").is_file():
        import yaml

        config = yaml.safe_load((p / "config.yaml").read_text())
        if config.get("dataset"):  # an offline run (recipes/bc_offline.py): its import
            found = Path(config["dataset"])
            if not (found / METADATA).is_file():
                raise FileNotFoundError(f"{p} trained on {found}, which holds no dataset")
            return found, split
        env = dict(config.get("env") or {})
        if isinstance(env.get("task"), list):
            env["task"] = task or env["task"][0]
        elif task:
            env["task"] = task
        known = EnvConfig.__dataclass_fields__
        data_known = DataConfig.__dataclass_fields__
        env_cfg = EnvConfig(**{k: v for k, v in env.items() if k in known})
        data_cfg = DataConfig(**{k: v for k, v in (config.get("data") or {}).items()
                                 if k in data_known})
        found = dataset_dir(env_cfg, data_cfg)
        if not (found / METADATA).is_file():
            raise FileNotFoundError(
                f"{p} trained on {found}, which holds no dataset (moved, or another "
                "data.root?); pass the dataset directory itself")
        return found, split
    raise FileNotFoundError(
        f"{p} is neither a dataset (no {METADATA}), a split of one, nor a run directory "
        "(no config.yaml); datasets live under data.root (default data/demos), e.g. "
        "data/demos/button-press_corner_1024pts_224px (python recipes/collect_metaworld.py)")


def load_episode(dataset: str | os.PathLike, split: str, episode: int) -> TensorDictBase:
    """The steps of ``episode`` (value of the ``episode`` key) in ``dataset/split``, in order.

    Raises:
        ValueError: an unknown split or episode (names the ones there are).
    """
    dataset = Path(dataset)
    verify_files(dataset, _metadata(dataset),  # a flipped byte is refused, as training does
                 redo=f"it was damaged after it was written; {REMAKE_ADVICE}")
    if not (dataset / split).is_dir():
        there = sorted(d.name for d in dataset.iterdir() if d.is_dir() and not
                       d.name.startswith("."))
        raise ValueError(f"{dataset} has no split {split!r}; it has {there}")
    td = load_split_dir(dataset, split)
    ids = td.get(keys.EPISODE).reshape(-1)
    episodes = sorted(set(ids.tolist()))
    if episode not in episodes:
        raise ValueError(f"no episode {episode} in {dataset.name}/{split}; episodes: "
                         f"{episodes[0]}..{episodes[-1]} ({len(episodes)})")
    return td[ids == episode].clone()


def _metadata(dataset: Path) -> dict[str, Any]:
    """``metadata.json`` of any dataset format this viewer reads (its file checksums)."""
    try:
        meta = json.loads((dataset / METADATA).read_text())
    except (OSError, ValueError) as err:
        raise DatasetCorruptedError(f"{dataset}/{METADATA} is unreadable ({err}); "
                                    f"{REMAKE_ADVICE}") from err
    if not isinstance(meta, dict) or meta.get("complete") is not True:
        raise DatasetCorruptedError(f"{dataset} is not marked complete (its writing was "
                                    f"interrupted); {REMAKE_ADVICE}")
    return meta


def frame_steps(length: int, count: int) -> list[int]:
    """``count`` evenly spaced step indices from the first to the last (all if shorter)."""
    count = max(1, min(count, length))
    return sorted({round(i * (length - 1) / max(count - 1, 1)) for i in range(count)})


def _np(td: TensorDictBase, key: Any) -> np.ndarray | None:
    value = td.get(key, None)
    return None if value is None else torch.as_tensor(value).cpu().numpy()


def _clouds(td: TensorDictBase) -> np.ndarray:
    """The ``point_cloud`` steps (every dataset stores them)."""
    return torch.as_tensor(td.get(keys.POINT_CLOUD)).cpu().numpy()


def _colours(td: TensorDictBase) -> np.ndarray | None:
    rgb = _np(td, keys.POINT_RGB)
    return None if rgb is None else (np.clip(rgb, 0, 1) * 255).round().astype(np.uint8)


def _plot_signals(ax: Any, td: TensorDictBase, steps: list[int],
                  action_names: list[str] | None) -> None:
    """The sheet's last row: actions (10 at most) and robot state (4), the pictured steps
    marked, and the first success."""
    action = _np(td, keys.ACTION)
    if action is not None:
        for i in range(min(action.shape[1], 10)):
            name = action_names[i] if action_names and i < len(action_names) else f"[{i}]"
            ax.plot(action[:, i], lw=1, label=f"action {name}")
    state = _np(td, keys.ROBOT_STATE)
    if state is not None:
        for i in range(min(state.shape[1], 4)):
            ax.plot(state[:, i], lw=1, ls="--", label=f"robot_state[{i}]")
    for t in steps:
        ax.axvline(t, color="grey", lw=0.5)
    success = _np(td, ("next", keys.SUCCESS))
    if success is not None and success.any():
        ax.axvline(int(np.argmax(success.reshape(-1))), color="green", lw=1.5,
                   label="first success")
    ax.set_xlabel("step")
    ax.legend(fontsize=6, ncol=4, loc="upper right")


def episode_sheet(td: TensorDictBase, steps: list[int], path: str | os.PathLike, title: str,
                  action_names: list[str] | None = None) -> Path:
    """The PNG sheet: one row per step (image | oblique | top), then actions and state.

    Without stored RGB the stored depth map (imported recordings) is shown instead."""
    import matplotlib

    path = Path(path)
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    clouds, pixels = _clouds(td), _np(td, keys.PIXELS)
    depth = _np(td, keys.DEPTH) if pixels is None else None
    rgb = _colours(td)
    bounds = cloud_bounds(clouds)

    def pictures(t: int) -> list[tuple[str, np.ndarray]]:
        pics = [] if pixels is None else [("camera", pixels[t])]
        if depth is not None:
            pics.append(("depth", depth_image(depth[t])))
        pics += [(f"{view} view", render_point_cloud(clouds[t], 256, bounds=bounds, view=view))
                 for view in ("oblique", "top")]
        if rgb is not None:  # the points' own colours
            pics.append(("point colours", render_point_cloud(
                clouds[t], 256, bounds=bounds, view="oblique", colours=rgb[t])))
        return pics

    rows = [pictures(t) for t in steps]
    cols = len(rows[0])
    fig = plt.figure(figsize=(3 * cols, 2.8 * len(steps) + 2.6), dpi=90)
    grid = fig.add_gridspec(len(steps) + 1, cols, height_ratios=[1] * len(steps) + [0.9])
    for r, (t, pics) in enumerate(zip(steps, rows, strict=True)):
        for c, (name, pic) in enumerate(pics):
            ax = fig.add_subplot(grid[r, c])
            ax.imshow(pic)
            ax.set_title(f"step {t}: {name}", fontsize=8)
            ax.axis("off")
    _plot_signals(fig.add_subplot(grid[-1, :]), td, steps, action_names)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def episode_video(td: TensorDictBase, path: str | os.PathLike, fps: int = 20) -> Path:
    """Every step as camera image (if stored) | point cloud, as an MP4."""
    path = Path(path)
    clouds, pixels = _clouds(td), _np(td, keys.PIXELS)
    bounds = cloud_bounds(clouds)
    size = pixels.shape[1] if pixels is not None else 224
    frames = []
    for t, cloud in enumerate(clouds):
        pic = render_point_cloud(cloud, size, bounds=bounds)
        frames.append(pic if pixels is None else side_by_side(pixels[t], pic))
    return write_mp4(np.stack(frames), path, fps)


def export_episode(dataset: str | os.PathLike, out: str | os.PathLike, *, episode: int = 0,
                   split: str = "train", frames: int = 4, video: bool = True,
                   task: str | None = None) -> list[Path]:
    """Write the episode's PNG sheet, MP4 and PLY clouds under ``out``; returns the paths."""
    root, split = resolve_dataset(dataset, split, task)
    td = load_episode(root, split, episode)
    steps = frame_steps(td.batch_size[0], frames)
    out = Path(out)
    meta = json.loads((root / METADATA).read_text())
    what = " / ".join(str(meta[k]) for k in ("task", "camera") if k in meta) or root.name
    if meta.get("frame"):  # an imported recording: which frame its clouds are in
        what += f" ({meta['frame']} frame)"
    title = f"{what}: {split} episode {episode} ({td.batch_size[0]} steps)"
    names = (meta.get("actions") or {}).get("names")
    written = [episode_sheet(td, steps, out / f"episode{episode}.png", title, names)]
    if video:
        written.append(episode_video(td, out / f"episode{episode}.mp4"))
    clouds, rgb = _clouds(td), _colours(td)
    for t in steps:
        written.append(write_ply(clouds[t], out / f"episode{episode}_t{t:03d}.ply",
                                 None if rgb is None else rgb[t]))
    return written


def rerun_app_id(dataset: str | os.PathLike, split: str, episode: int) -> str:
    """The rerun application id of an episode's recording.

    Rerun ids are entry names (letters, digits, ``_`` and ``-``); any other character
    (a ``/``, a ``.``) makes rerun rename the id and warn on every save.

    Examples:
        >>> rerun_app_id("data/demos/reach_corner_1024pts", "train", 3)
        'lift3d_rl-reach_corner_1024pts-train-episode3'
    """
    name = f"lift3d_rl-{Path(dataset).name}-{split}-episode{episode}"
    return re.sub(r"[^A-Za-z0-9_-]+", "-", name)


def log_rerun(dataset: str | os.PathLike, *, episode: int = 0, split: str = "train",
              save: str | os.PathLike | None = None, task: str | None = None) -> None:
    """Stream the episode to the rerun viewer (spawned), or to an ``.rrd`` file ``save``.

    Raises:
        ImportError: rerun is not installed (names the extra to install).
    """
    try:
        import rerun as rr
    except ImportError as err:
        raise ImportError("rerun is not installed: pip install 'lift3d_rl[viz]' (or "
                          "rerun-sdk); without it, use the PNG/MP4/PLY export") from err
    root, split = resolve_dataset(dataset, split, task)
    td = load_episode(root, split, episode)
    rr.init(rerun_app_id(root, split, episode), spawn=save is None)
    if save is not None:
        rr.save(str(save))
    clouds, pixels, rgb = _clouds(td), _np(td, keys.PIXELS), _colours(td)
    action = _np(td, keys.ACTION)
    low, high = cloud_bounds(clouds)
    set_time = getattr(rr, "set_time_sequence", None)
    scalar: Any = getattr(rr, "Scalars", None) or getattr(rr, "Scalar", None)  # older rerun: Scalar
    for t in range(td.batch_size[0]):
        if set_time is not None:
            set_time("step", t)
        else:  # rerun >= 0.23
            rr.set_time("step", sequence=t)
        colours = rgb[t] if rgb is not None else height_colours(clouds[t][:, 2], low[2], high[2])
        rr.log("world/point_cloud", rr.Points3D(clouds[t], colors=colours, radii=0.004))
        if pixels is not None:
            rr.log("camera/image", rr.Image(pixels[t]))
        if action is not None:
            for i, a in enumerate(action[t]):
                rr.log(f"action/{i}", scalar(float(a)))
