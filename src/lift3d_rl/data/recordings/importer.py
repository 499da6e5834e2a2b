"""Recorded episodes -> a demonstration dataset on disk (:func:`import_episodes`).

The steps, in order: the target and settings checked (:func:`_check_target`: ``--out``
never overlaps the recording, and only a dataset of ours is ever replaced); every episode
checked, then converted and staged block by block (:func:`_stage_episode`: clouds by
:class:`~lift3d_rl.data.recordings.clouds.CloudBuilder` or, for recorded clouds, by
:func:`~lift3d_rl.data.recordings.clouds.sample_recorded_points`, with their colours;
actions to the training representation); the validation split (:func:`_held_out`); the
metadata with the training
split's action stats (:func:`_metadata`); then
:class:`~lift3d_rl.data.storage_stream.StreamedDataset` lays out memory-mapped TensorDicts
with the same keys as collected demos and sha256 checksums, in a temporary directory
renamed into place only when complete: nothing appears at ``dst`` unless every episode
passed.

Memory: episodes are read and converted :func:`block_frames` frames at a time (the
frames of one block take at most :data:`BLOCK_BYTES`, 64 MB, as decoded depth plus its
metric copy, e.g. 35 frames of 480x640 depth), and each block's steps go to disk before the
next is read. The peak is that block, one frame's per-pixel cloud (12 bytes a pixel per
camera, with its temporaries a few times that) and each episode's actions and state
(~100 bytes a frame): it does not grow with the length of an episode.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from lift3d_rl import keys
from lift3d_rl.cameras import CameraRig
from lift3d_rl.data.recordings.actions import ActionStats
from lift3d_rl.data.recordings.clouds import CloudBuilder, sample_recorded_points
from lift3d_rl.data.recordings.diagnose import no_point_error, no_recorded_point_error
from lift3d_rl.data.recordings.episodes import (
    SUITE,
    ImportSettings,
    RecordedEpisode,
    RecordingError,
    check_episode,
)
from lift3d_rl.data.storage_guard import check_output_dir
from lift3d_rl.data.storage_stream import StreamedDataset

__all__ = ["BLOCK_BYTES", "block_frames", "import_episodes"]

BLOCK_BYTES = 64 << 20  # decoded frames held at once (see the module docstring)
MAX_BLOCK_FRAMES = 1024


@dataclass
class _Staged:
    """What is kept of a staged episode: its id, length, task, training-form actions and
    the bounds of its clouds (for the metadata; the steps themselves are on disk)."""

    index: int
    length: int
    task: str
    actions: torch.Tensor
    low: torch.Tensor
    high: torch.Tensor


def import_episodes(
    episodes: Iterable[RecordedEpisode],
    dst: str | os.PathLike,
    settings: ImportSettings,
    *,
    calibration: CameraRig | None,
    source: dict[str, Any],
    overwrite: bool = False,
    progress: bool = False,
) -> Path:
    """Check, convert and write recorded episodes as a demonstration dataset at ``dst``.

    Episodes are converted and written block by block (see the module docstring for the
    memory bound); their depth may be arrays or lazily read frames (anything with a
    ``shape`` whose slices ``[a:b]`` are arrays).

    Args:
        episodes: what an importer read (checked one by one, each before it is converted).
        dst: the dataset directory to write (atomically).
        settings: points, crop box, action layout, validation split.
        calibration: the cameras of depth recordings (None for recorded clouds).
        source: where the recording came from (format, ``path``, version; stored). ``dst``
            may not be, be inside, or contain ``source["path"]``.
        overwrite: replace an existing dataset at ``dst`` (only a dataset written by
            lift3d_rl: anything else there is never deleted).

    Returns:
        ``dst``.

    Raises:
        RecordingError: a bad episode or setting (the message names the file and the fix);
            nothing is written.
        DatasetError: ``dst`` overlaps the recording, or is not a dataset of ours.
        FileExistsError: ``dst`` exists and ``overwrite`` is false.
    """
    dst = Path(dst)
    _check_target(dst, settings, source, overwrite=overwrite)
    with StreamedDataset(dst, option="--out") as out:
        staged = _stage_episodes(tqdm(episodes, desc=f"import {dst.name}",
                                      disable=not progress), settings, calibration, out)
        if not staged:
            raise RecordingError(f"{source.get('path', 'the recording')} holds no episodes")
        val_ids = _held_out([e.index for e in staged], settings)
        parts = {"train": [e for e in staged if e.index not in val_ids],
                 "val": [e for e in staged if e.index in val_ids]}
        parts = {k: v for k, v in parts.items() if v}
        meta = _metadata(dst, settings, calibration, source, parts, out.keys_info)
        return out.finish({k: [e.index for e in v] for k, v in parts.items()}, meta)


def _check_target(dst: Path, settings: ImportSettings, source: dict[str, Any], *,
                  overwrite: bool) -> None:
    """What fails before any episode is read: an output that overlaps the recording or is
    not ours to replace, an existing ``dst`` without ``overwrite``, half a crop box."""
    check_output_dir(dst, sources=[source["path"]] if source.get("path") else [],
                     overwrite=overwrite, option="--out")
    if (settings.crop_low is None) != (settings.crop_high is None):
        raise RecordingError("give both crop_low and crop_high (--crop-low/--crop-high), or "
                             "neither")


def block_frames(ep: RecordedEpisode, calibration: CameraRig | None,
                 settings: ImportSettings) -> int:
    """Frames per block: as many as fit :data:`BLOCK_BYTES` of decoded input (1 to 1024)."""
    per_frame = 0
    if ep.point_cloud is not None:
        per_frame += int(np.prod(ep.point_cloud.shape[1:])) * 8  # as read + float32 xyz
    elif calibration is not None:  # stored depth (<= 4 bytes), its metres, stored depth
        per_frame += sum(c.height * c.width * (8 + 4 * settings.store_depth + 3 * bool(ep.rgb))
                         for c in calibration.cameras)
    return int(np.clip(BLOCK_BYTES // max(per_frame, 1), 1, MAX_BLOCK_FRAMES))


def _stage_episodes(episodes: Iterable[RecordedEpisode], settings: ImportSettings,
                    calibration: CameraRig | None, out: StreamedDataset) -> list[_Staged]:
    """Every episode checked, then converted and written to ``out`` block by block."""
    cal_file = calibration.source if calibration is not None else None
    builder: CloudBuilder | None = None
    staged: list[_Staged] = []
    dims: set[tuple[int, int]] = set()
    seen: set[int] = set()
    for ep in episodes:
        check_episode(ep, calibration, settings.actions, cal_file)
        if ep.index in seen:
            raise RecordingError(f"episode {ep.index} ({ep.source}) appears twice; episode "
                                 "ids must be unique")
        seen.add(ep.index)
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
            first = builder.to_metres([np.asarray(ep.depth[n][0:1])[0]
                                       for n in calibration.names])
            for doubt in calibration.scene_warnings(first, box_low=settings.crop_low,
                                                    box_high=settings.crop_high):
                warnings.warn(doubt, stacklevel=2)
        staged.append(_stage_episode(ep, builder if ep.point_cloud is None else None,
                                     settings, calibration, out))
    return staged


def _stage_episode(ep: RecordedEpisode, builder: CloudBuilder | None,
                   settings: ImportSettings, calibration: CameraRig | None,
                   out: StreamedDataset) -> _Staged:
    """One checked episode converted and appended to ``out``, one block at a time."""
    actions = torch.from_numpy(settings.actions.to_training(ep.action))
    low = torch.full((3,), float("inf"))
    high = torch.full((3,), float("-inf"))
    step = block_frames(ep, calibration, settings)
    for t0 in range(0, ep.length, step):
        block = _block_steps(ep, t0, min(t0 + step, ep.length), builder, settings,
                             calibration, actions)
        pts = block.get(keys.POINT_CLOUD).reshape(-1, 3)
        low, high = torch.minimum(low, pts.amin(0)), torch.maximum(high, pts.amax(0))
        out.append(ep.index, block)
    return _Staged(ep.index, ep.length, ep.task, actions, low, high)


def _clouds(ep: RecordedEpisode, t0: int, t1: int, builder: CloudBuilder | None,
            settings: ImportSettings, calibration: CameraRig | None
            ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, np.ndarray | None]:
    """Frames ``t0:t1``: ``((n, num_points, 3) clouds, (n, num_points, 3) colours of recorded
    coloured clouds or None, (n, 1) counts, first camera's metric depth or None)``; a frame
    without any point raises the diagnosing error."""
    where = f"episode {ep.index} ({ep.source})"
    if builder is None:
        assert ep.point_cloud is not None
        recorded = np.asarray(ep.point_cloud[t0:t1])
        colours = None if ep.point_rgb is None else np.asarray(ep.point_rgb[t0:t1])
        outs = []
        for t, p in enumerate(recorded):
            try:  # each point's colour (when recorded) follows its point through crop and FPS
                outs.append(sample_recorded_points(p, None if colours is None else colours[t],
                                                   settings.num_points,
                                                   crop_low=settings.crop_low,
                                                   crop_high=settings.crop_high,
                                                   fps_method=settings.fps_method))
            except ValueError as err:
                if "no valid point" not in str(err):
                    raise
                raise no_recorded_point_error(where, t0 + t, p, settings.crop_low,
                                              settings.crop_high) from None
        rgb = None if colours is None else torch.stack([_given(c) for _, c, _ in outs])
        return (torch.stack([c for c, _, _ in outs]), rgb,
                torch.stack([k for _, _, k in outs]), None)
    assert calibration is not None
    raw = [np.asarray(ep.depth[name][t0:t1]) for name in calibration.names]
    metres = builder.to_metres(raw)
    clouds, counts = [], []
    for t in range(t1 - t0):
        try:  # the sampler finds the valid rows anyway: no second pass over them here
            cloud, k = builder([m[t] for m in metres])
        except ValueError as err:
            if "no valid point" not in str(err):
                raise
            raise no_point_error(where, t0 + t, calibration, [r[t] for r in raw],
                                 settings.crop_low, settings.crop_high) from None
        clouds.append(cloud)
        counts.append([k])
    return torch.stack(clouds), None, torch.tensor(counts, dtype=torch.int64), metres[0]


def _given(colour: torch.Tensor | None) -> torch.Tensor:
    """A sampled cloud's colours, which :func:`sample_recorded_points` returns when given."""
    assert colour is not None
    return colour


def _block_steps(ep: RecordedEpisode, t0: int, t1: int, builder: CloudBuilder | None,
                 settings: ImportSettings, calibration: CameraRig | None,
                 actions: torch.Tensor) -> TensorDict:
    """The demonstration steps ``t0:t1`` of one checked episode (the collected demos' keys)."""
    n = t1 - t0
    clouds, colours, counts, depth_m = _clouds(ep, t0, t1, builder, settings, calibration)
    last = torch.zeros(n, 1, dtype=torch.bool)
    last[-1] = t1 == ep.length
    td = TensorDict({
        keys.POINT_CLOUD: clouds.float(),
        keys.NUM_VALID_POINTS: counts,
        keys.ACTION: actions[t0:t1],
        keys.EPISODE: torch.full((n, 1), ep.index, dtype=torch.int64),
        keys.STEP: torch.arange(t0, t1, dtype=torch.int64).unsqueeze(1),
        keys.SEED: torch.full((n, 1), ep.index, dtype=torch.int64),
        "next": {"done": last.clone(), "terminated": torch.zeros(n, 1, dtype=torch.bool),
                 "truncated": last.clone(), "reward": torch.zeros(n, 1),
                 keys.SUCCESS: torch.zeros(n, 1, dtype=torch.bool)},
    }, batch_size=[n])
    if ep.state is not None:  # no robot state recorded: no key (a zero-size file cannot map)
        td.set(keys.ROBOT_STATE, torch.from_numpy(np.asarray(ep.state[t0:t1], dtype=np.float32)))
    if colours is not None:
        td.set(keys.POINT_RGB, colours.float())
    if settings.store_depth and depth_m is not None:
        td.set(keys.DEPTH, torch.from_numpy(depth_m))
    if settings.store_pixels and ep.rgb:
        # the first calibrated camera's frames; recorded clouds (DP3): the one image stream
        first = calibration.cameras[0].name if calibration is not None else next(iter(ep.rgb))
        if first in ep.rgb:
            td.set(keys.PIXELS, torch.from_numpy(np.ascontiguousarray(ep.rgb[first][t0:t1])))
    return td


def _metadata(dst: Path, settings: ImportSettings, calibration: CameraRig | None,
              source: dict[str, Any], parts: dict[str, list[_Staged]],
              keys_info: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The dataset's metadata: task, cameras, crop / workspace box, action layout and the
    training split's stats, specs, splits, settings and the stored keys."""
    layout = settings.actions
    train_actions = torch.cat([e.actions for e in parts["train"]])
    a_dim = int(train_actions.shape[-1])
    stats = ActionStats.fit(train_actions, normalization=settings.normalization,
                            identity_dims=range(3, 9) if layout.is_pose else ())
    crop_low, crop_high = _workspace(settings, parts["train"])
    state = keys_info.get(keys.ROBOT_STATE)
    state_dim = 0 if state is None else int(state["shape"][-1])
    tasks = [e.task for v in parts.values() for e in v]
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
        "splits": {k: {"episodes": len(v), "steps": int(sum(e.length for e in v)),
                       "source_episodes": [e.index for e in v]}
                   for k, v in parts.items()},
        "max_episode_steps": max(e.length for v in parts.values() for e in v),
        "settings": {"val_episodes": settings.val_episodes, "val_fraction": settings.val_fraction,
                     "val_episode_ids": settings.val_episode_ids,
                     "seed": settings.seed, "normalization": settings.normalization,
                     "fps_method": settings.fps_method},
        "keys": keys_info,
    }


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


def _workspace(settings: ImportSettings, train: Sequence[_Staged]
               ) -> tuple[list[float], list[float]]:
    """The crop box, or (no crop given) the training clouds' bounds padded by 5 %: the
    box the ``workspace`` point normalisation maps to ``[-1, 1]^3``."""
    if settings.crop_low is not None and settings.crop_high is not None:
        return [float(v) for v in settings.crop_low], [float(v) for v in settings.crop_high]
    lo = torch.stack([e.low for e in train]).amin(0)
    hi = torch.stack([e.high for e in train]).amax(0)
    pad = (hi - lo).clamp_min(1e-3) * 0.05
    return (lo - pad).tolist(), (hi + pad).tolist()

