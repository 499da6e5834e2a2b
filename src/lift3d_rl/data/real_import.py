"""Recorded episodes -> a demonstration dataset on disk (:func:`import_episodes`).

The steps, in order: the target and settings checked (:func:`_check_target`); every
episode checked and converted (:func:`_convert_episodes`: clouds by
:class:`~lift3d_rl.data.real_clouds.CloudBuilder` or, for recorded clouds, by
:func:`~lift3d_rl.data.real_clouds.sample_recorded_points`, with their colours; actions to
the training representation); the validation split (:func:`_split`); the metadata with the training
split's action stats (:func:`_metadata`); then
:func:`~lift3d_rl.data.storage.write_dataset`: memory-mapped TensorDicts with the same
keys as collected demos, sha256 checksums, written to a temporary directory and renamed
into place only when complete. Nothing is written before every episode has passed.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from lift3d_rl import keys
from lift3d_rl.data.actions import ActionStats
from lift3d_rl.data.calibration import Calibration
from lift3d_rl.data.real_clouds import CloudBuilder, sample_recorded_points
from lift3d_rl.data.real_episodes import (
    SUITE,
    ImportSettings,
    RecordedEpisode,
    RecordingError,
    check_episode,
)
from lift3d_rl.data.storage import write_dataset

__all__ = ["import_episodes"]


def import_episodes(
    episodes: Iterable[RecordedEpisode],
    dst: str | os.PathLike,
    settings: ImportSettings,
    *,
    calibration: Calibration | None,
    source: dict[str, Any],
    overwrite: bool = False,
    progress: bool = False,
) -> Path:
    """Check, convert and write recorded episodes as a demonstration dataset at ``dst``.

    Args:
        episodes: what an importer read (checked one by one, all before writing).
        dst: the dataset directory to write (atomically).
        settings: points, crop box, action layout, validation split.
        calibration: the cameras of depth recordings (None for recorded clouds).
        source: where the recording came from (format, path, version; stored).
        overwrite: replace an existing dataset at ``dst``.

    Returns:
        ``dst``.

    Raises:
        RecordingError: a bad episode or setting (the message names the file and the fix);
            nothing is written.
        FileExistsError: ``dst`` exists and ``overwrite`` is false.
    """
    dst = Path(dst)
    _check_target(dst, settings, overwrite=overwrite)
    converted, tasks = _convert_episodes(tqdm(episodes, desc=f"import {dst.name}",
                                              disable=not progress), settings, calibration)
    if not converted:
        raise RecordingError(f"{source.get('path', 'the recording')} holds no episodes")
    parts = _split(converted, settings)
    splits = {k: cast(TensorDict, torch.cat(v, 0)) for k, v in parts.items() if v}
    meta = _metadata(dst, settings, calibration, source, parts, splits, tasks)
    return write_dataset(dst, splits, meta)


def _check_target(dst: Path, settings: ImportSettings, *, overwrite: bool) -> None:
    """The settings that fail before any episode is read: an existing ``dst``, half a crop box."""
    if dst.exists() and not overwrite:
        raise FileExistsError(f"{dst} already exists; pass --overwrite to replace it (or pick "
                              "another --out)")
    if (settings.crop_low is None) != (settings.crop_high is None):
        raise RecordingError("give both crop_low and crop_high (--crop-low/--crop-high), or "
                             "neither")


def _convert_episodes(episodes: Iterable[RecordedEpisode], settings: ImportSettings,
                      calibration: Calibration | None
                      ) -> tuple[list[tuple[int, TensorDict]], list[str]]:
    """Every episode checked, then converted to steps: ``([(source index, steps)], tasks)``.

    One pass, episode by episode: check it, then convert it (only its clouds are kept, not
    its depth frames); nothing is written until every episode has passed.
    """
    cal_file = calibration.source if calibration is not None else None
    builder: CloudBuilder | None = None
    converted: list[tuple[int, TensorDict]] = []
    tasks: list[str] = []
    dims: set[tuple[int, int]] = set()
    for ep in episodes:
        check_episode(ep, calibration, settings.actions, cal_file)
        dims.add((int(ep.action.shape[1]), 0 if ep.state is None else int(ep.state.shape[1])))
        if len(dims) > 1:
            raise RecordingError(f"episode {ep.index} ({ep.source}): episodes disagree in "
                                 f"(action, state) sizes {sorted(dims)}; import them as "
                                 "separate datasets")
        if ep.point_cloud is None and builder is None:
            assert calibration is not None
            builder = CloudBuilder(calibration, settings.num_points,
                                   crop_low=settings.crop_low, crop_high=settings.crop_high,
                                   fps_method=settings.fps_method)
        converted.append((ep.index, _episode_steps(ep, builder if ep.point_cloud is None
                                                   else None, settings, calibration)))
        tasks.append(ep.task)
    return converted, tasks


def _split(converted: Sequence[tuple[int, TensorDict]], settings: ImportSettings
           ) -> dict[str, list[TensorDict]]:
    """The converted episodes as ``{"train": [...], "val": [...]}`` (see :func:`_held_out`)."""
    val_ids = _held_out([i for i, _ in converted], settings)
    parts: dict[str, list[TensorDict]] = {"train": [], "val": []}
    for index, td in converted:
        parts["val" if index in val_ids else "train"].append(td)
    return parts


def _metadata(dst: Path, settings: ImportSettings, calibration: Calibration | None,
              source: dict[str, Any], parts: dict[str, list[TensorDict]],
              splits: dict[str, TensorDict], tasks: Sequence[str]) -> dict[str, Any]:
    """The dataset's metadata: task, cameras, crop / workspace box, action layout and the
    training split's stats, specs, splits, settings and the stored keys."""
    layout = settings.actions
    a_dim = int(splits["train"].get(keys.ACTION).shape[-1])
    stats = ActionStats.fit(splits["train"].get(keys.ACTION),
                            normalization=settings.normalization,
                            identity_dims=range(3, 9) if layout.is_pose else ())
    crop_low, crop_high = _workspace(settings, splits["train"])
    state = splits["train"].get(keys.ROBOT_STATE, None)
    state_dim = 0 if state is None else int(state.shape[-1])
    name = settings.task or next((t for t in tasks if t), "") or str(
        source.get("name") or Path(str(source.get("path", dst.name))).name)
    camera = "+".join(calibration.names) if calibration is not None else "recorded"
    return {
        "suite": SUITE, "task": name, "tasks": sorted({t for t in tasks if t}),
        "camera": camera, "num_points": settings.num_points,
        "crop_low": crop_low, "crop_high": crop_high,
        "crop_given": settings.crop_low is not None,
        "frame": calibration.frame if calibration is not None else source.get("frame", "unknown"),
        "calibration": calibration.to_dict() if calibration is not None else None,
        "source": source,
        "actions": {"layout": layout.to_dict(), "stats": stats.to_dict(),
                    "names": layout.dim_names(a_dim)},
        "specs": {"action": {"shape": [a_dim], "low": float(min(stats.low)),
                             "high": float(max(stats.high))},
                  "robot_state": {"shape": [state_dim] if state_dim else None}},
        "splits": {k: {"episodes": len(v), "steps": int(sum(t.shape[0] for t in v)),
                       "source_episodes": [int(t.get(keys.EPISODE)[0]) for t in v]}
                   for k, v in parts.items() if v},
        "max_episode_steps": max(int(td.batch_size[0]) for v in parts.values() for td in v),
        "settings": {"val_episodes": settings.val_episodes, "val_fraction": settings.val_fraction,
                     "val_episode_ids": settings.val_episode_ids,
                     "seed": settings.seed, "normalization": settings.normalization,
                     "fps_method": settings.fps_method},
        "keys": {".".join(k) if isinstance(k, tuple) else k:
                 {"shape": list(splits["train"].get(k).shape[1:]),
                  "dtype": str(splits["train"].get(k).dtype).removeprefix("torch.")}
                 for k in sorted(splits["train"].keys(True, True), key=str)},
    }


def _episode_steps(ep: RecordedEpisode, builder: CloudBuilder | None, settings: ImportSettings,
                   calibration: Calibration | None) -> TensorDict:
    """The demonstration steps of one checked episode (the collected demos' keys)."""
    n = ep.length
    colours: torch.Tensor | None = None
    if ep.point_cloud is not None and builder is None:
        clouds, colours, counts = _sample_given_clouds(ep, settings)
    else:
        assert builder is not None and calibration is not None
        metres = builder.to_metres([ep.depth[name] for name in calibration.names])
        out = [builder([m[t] for m in metres]) for t in range(n)]
        clouds = torch.stack([c for c, _ in out])
        counts = torch.tensor([[k] for _, k in out], dtype=torch.int64)
    last = torch.zeros(n, 1, dtype=torch.bool)
    last[-1] = True
    td = TensorDict({
        keys.POINT_CLOUD: clouds.float(),
        keys.NUM_VALID_POINTS: counts,
        keys.ACTION: torch.from_numpy(settings.actions.to_training(ep.action)),
        keys.EPISODE: torch.full((n, 1), ep.index, dtype=torch.int64),
        keys.STEP: torch.arange(n, dtype=torch.int64).unsqueeze(1),
        keys.SEED: torch.full((n, 1), ep.index, dtype=torch.int64),
        "next": {"done": last.clone(), "terminated": torch.zeros(n, 1, dtype=torch.bool),
                 "truncated": last.clone(), "reward": torch.zeros(n, 1),
                 keys.SUCCESS: torch.zeros(n, 1, dtype=torch.bool)},
    }, batch_size=[n])
    if ep.state is not None:  # no robot state recorded: no key (a zero-size file cannot map)
        td.set(keys.ROBOT_STATE, torch.from_numpy(np.asarray(ep.state, dtype=np.float32)))
    if colours is not None:
        td.set(keys.POINT_RGB, colours.float())
    if settings.store_depth and calibration is not None and ep.depth:
        cal = calibration.cameras[0]
        td.set(keys.DEPTH, torch.from_numpy(cal.to_metres(ep.depth[cal.name])))
    if settings.store_pixels and ep.rgb:
        # the first calibrated camera's frames; recorded clouds (DP3): the one image stream
        first = calibration.cameras[0].name if calibration is not None else next(iter(ep.rgb))
        if first in ep.rgb:
            td.set(keys.PIXELS, torch.from_numpy(np.ascontiguousarray(ep.rgb[first])))
    return td



def _sample_given_clouds(ep: RecordedEpisode, settings: ImportSettings
                         ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
    """Clouds recorded as points (DP3): crop, then FPS to ``num_points`` (same transforms);
    each point's colour (when recorded) follows its point."""
    assert ep.point_cloud is not None
    colours = None if ep.point_rgb is None else np.asarray(ep.point_rgb)
    outs = [sample_recorded_points(p, None if colours is None else colours[t],
                                   settings.num_points, crop_low=settings.crop_low,
                                   crop_high=settings.crop_high, fps_method=settings.fps_method)
            for t, p in enumerate(np.asarray(ep.point_cloud))]
    rgb = None if colours is None else torch.stack([c for _, c, _ in outs])  # type: ignore[misc]
    return torch.stack([p for p, _, _ in outs]), rgb, torch.stack([n for _, _, n in outs])


def _held_out(indices: Sequence[int], settings: ImportSettings) -> set[int]:
    """The source ids of the validation episodes (given ids, a count or a fraction; seeded)."""
    n = len(indices)
    if settings.val_episode_ids is not None:
        unknown = sorted(set(settings.val_episode_ids) - set(indices))
        if unknown:
            raise RecordingError(f"held-out episodes {unknown} are not in the recording "
                                 f"(episodes {sorted(indices)[:10]}...)")
        if len(set(settings.val_episode_ids)) >= n:
            raise RecordingError("every episode is held out; keep some for training")
        return {int(i) for i in settings.val_episode_ids}
    k = (settings.val_episodes if settings.val_episodes is not None
         else (max(1, int(round(settings.val_fraction * n))) if n > 1 and settings.val_fraction > 0
               else 0))
    if k >= n:
        raise RecordingError(f"{k} validation episodes leave none of the {n} for training; "
                             "lower --val-episodes")
    perm = np.random.default_rng(settings.seed).permutation(n)[:k]
    return {int(indices[i]) for i in perm}


def _workspace(settings: ImportSettings, train: TensorDict) -> tuple[list[float], list[float]]:
    """The crop box, or (no crop given) the training clouds' bounds padded by 5 %: the
    box the ``workspace`` point normalisation maps to ``[-1, 1]^3``."""
    if settings.crop_low is not None and settings.crop_high is not None:
        return [float(v) for v in settings.crop_low], [float(v) for v in settings.crop_high]
    pts = train.get(keys.POINT_CLOUD).reshape(-1, 3)
    lo, hi = pts.amin(0), pts.amax(0)
    pad = (hi - lo).clamp_min(1e-3) * 0.05
    return (lo - pad).tolist(), (hi + pad).tolist()

