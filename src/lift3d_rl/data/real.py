"""Recorded (real-robot) episodes -> the project's demonstration format.

The importers (:mod:`lift3d_rl.data.import_lerobot`, :mod:`lift3d_rl.data.import_zarr`)
read their format into :class:`RecordedEpisode` objects; everything after that is shared
and lives here:

* **clouds** (:class:`CloudBuilder`): each camera's depth goes through the simulator
  stack's own transforms, :class:`~lift3d_rl.envs.transforms.DepthToPointCloud` with the
  calibrated camera (invalid depth, far readings and the world-frame crop box become NaN
  rows), the cameras' rows are concatenated (fusion), and
  :class:`~lift3d_rl.envs.transforms.FarthestPointSample` keeps ``num_points``. The
  encoders then normalise the clouds exactly as for simulator demos (workspace box or
  unit sphere).
* **actions** (:mod:`lift3d_rl.data.actions`): the recorded columns are converted to the
  training representation; per-dimension stats of the training split are stored.
* **storage** (:func:`~lift3d_rl.data.storage.write_dataset`): memory-mapped TensorDicts
  with the same keys as collected demos (``point_cloud``, ``robot_state``, ``action``,
  ``episode``, ``step_count``, ...), sha256 checksums, written to a temporary directory
  and renamed into place only when complete. Every episode is checked (lengths agree, no
  NaN actions, the cameras' keys exist, depth units fit) *before* anything is written.

:func:`load_real_dataset` reads a dataset back (checksums verified) with the
:class:`~lift3d_rl.config.EnvConfig` its encoders need and the
:class:`~lift3d_rl.envs.EnvSpecs` its policies are built for: no simulator is involved.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.config import EnvConfig
from lift3d_rl.data.actions import ActionLayout, ActionStats
from lift3d_rl.data.calibration import Calibration, check_depth_units, load_calibration
from lift3d_rl.data.storage import (
    METADATA_FILE,
    DatasetError,
    DatasetNotFoundError,
    load_split_dir,
    read_metadata,
    verify_files,
    write_dataset,
)

__all__ = [
    "CloudBuilder",
    "ImportSettings",
    "RealDataset",
    "RecordedEpisode",
    "RecordingError",
    "RecordingSetup",
    "import_episodes",
    "load_real_dataset",
    "resolve_calibration",
    "run_importer",
    "sample_recorded_cloud",
]

SUITE = "real"  # metadata "suite" of imported recordings (no simulator behind them)


class RecordingError(DatasetError, ValueError):
    """A recording cannot be imported as it is (the message names the file and the fix)."""


@dataclass
class RecordedEpisode:
    """One recorded episode as an importer reads it (numpy, time first).

    Attributes:
        index: the episode's id in the source dataset.
        source: the file(s) it came from (named in error messages).
        action: ``(T, A)`` recorded actions.
        state: ``(T, S)`` robot state (proprioception), or None.
        depth: ``{camera name: (T, H, W)}`` depth as stored (units: the calibration's).
        rgb: ``{camera name: (T, H, W, 3)}`` uint8, optional.
        point_cloud: ``(T, P, 3 or 6)`` clouds already made (DP3 zarr), used when no depth.
        task: the task text.
    """

    index: int
    source: str
    action: np.ndarray
    state: np.ndarray | None = None
    depth: dict[str, np.ndarray] = field(default_factory=dict)
    rgb: dict[str, np.ndarray] = field(default_factory=dict)
    point_cloud: np.ndarray | None = None
    task: str = ""

    @property
    def length(self) -> int:
        return int(self.action.shape[0])


@dataclass
class ImportSettings:
    """How recordings become a dataset (shared by every importer's command line).

    Attributes:
        num_points: points per cloud after FPS.
        crop_low, crop_high: world-frame crop box (metres; the calibration's frame), or
            None: no crop (only invalid and out-of-range depth is dropped).
        actions: the recorded action columns (:class:`~lift3d_rl.data.actions.ActionLayout`).
        normalization: action normalisation the stats define (``zscore``, ``minmax``,
            ``none``); rotation columns are never rescaled.
        val_episodes: episodes held out for validation (seeded choice), or None for
            ``val_fraction``.
        val_fraction: fraction held out when ``val_episodes`` is None (at least one of two
            or more episodes).
        val_episode_ids: hold out exactly these source episodes (overrides both).
        seed: seeds the held-out choice.
        store_depth: also keep the metric depth ``(T, H, W)`` of the first camera.
        store_pixels: also keep its RGB frames (when recorded).
        task: dataset name (default: the first episode's task text, else the source name).
        fps_method: :data:`~lift3d_rl.envs.transforms.FPS_METHODS` entry.
    """

    num_points: int = 1024
    crop_low: list[float] | None = None
    crop_high: list[float] | None = None
    actions: ActionLayout = field(default_factory=ActionLayout)
    normalization: str = "zscore"
    val_episodes: int | None = None
    val_fraction: float = 0.1
    val_episode_ids: list[int] | None = None
    seed: int = 0
    store_depth: bool = False
    store_pixels: bool = False
    task: str | None = None
    fps_method: str = "bucket"


class CloudBuilder:
    """Depth of calibrated cameras -> one fused, cropped, FPS-sampled cloud per frame.

    Uses the simulator stack's transforms on each frame: one
    :class:`~lift3d_rl.envs.transforms.DepthToPointCloud` per camera (with its
    :class:`~lift3d_rl.data.calibration.CalibratedCamera`, the crop box inside), the rows
    of all cameras concatenated, then one
    :class:`~lift3d_rl.envs.transforms.FarthestPointSample`.

    Args:
        calibration: the cameras (their ``depth_scale`` and ``depth_range`` apply).
        num_points: points per output cloud.
        crop_low, crop_high: optional crop box in the calibration's frame.
        fps_method: FPS method of the sampler.
    """

    def __init__(self, calibration: Calibration, num_points: int, *,
                 crop_low: Sequence[float] | None = None,
                 crop_high: Sequence[float] | None = None, fps_method: str = "bucket") -> None:
        from lift3d_rl.envs.transforms import DepthToPointCloud, FarthestPointSample

        self.calibration = calibration
        self.to_cloud = [
            DepthToPointCloud(cam, crop_low=crop_low, crop_high=crop_high,
                              depth_key=f"depth_{i}", out_key=f"cloud_{i}", far_fraction=1.0)
            for i, cam in enumerate(calibration.pinholes())]
        self.sample = FarthestPointSample(num_points, companion_keys=(), method=fps_method)
        self.num_points = num_points

    def to_metres(self, raw: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Each camera's stored depth (its units, ``(..., H, W)``) -> float32 metres, readings
        outside its ``depth_range`` set to 0 (no point), in calibration order."""
        return [cal.to_metres(r) for cal, r in zip(self.calibration.cameras, raw, strict=True)]

    def per_pixel(self, depth_m: Sequence[np.ndarray]) -> torch.Tensor:
        """``(sum_c H_c W_c, 3)`` world points (NaN rows: no point) of one frame."""
        td = TensorDict({f"depth_{i}": torch.from_numpy(np.ascontiguousarray(d))
                         for i, d in enumerate(depth_m)})
        for t in self.to_cloud:
            td = t(td)
        return torch.cat([td.get(f"cloud_{i}") for i in range(len(self.to_cloud))], 0)

    def __call__(self, depth_m: Sequence[np.ndarray]) -> tuple[torch.Tensor, int]:
        """One frame: metric depth per camera -> ``((num_points, 3), valid point count)``."""
        td = self.sample(TensorDict({keys.POINT_CLOUD: self.per_pixel(depth_m)}))
        return td.get(keys.POINT_CLOUD), int(td.get(keys.NUM_VALID_POINTS))


def _check_episode(ep: RecordedEpisode, calibration: Calibration | None,
                   layout: ActionLayout, cal_file: str | None) -> None:
    """Every problem of one episode, raised before anything is written."""
    where = f"episode {ep.index} ({ep.source})"
    if ep.action.ndim != 2 or ep.length == 0:
        raise RecordingError(f"{where}: actions must be (T, A) with T >= 1; got "
                             f"{ep.action.shape}")
    lengths = {"action": ep.length}
    if ep.state is not None:
        lengths["state"] = int(ep.state.shape[0])
    for name, arr in {**ep.depth, **{f"{k} rgb": v for k, v in ep.rgb.items()}}.items():
        lengths[f"{name} frames" if " rgb" not in name else name] = int(arr.shape[0])
    if ep.point_cloud is not None:
        lengths["point_cloud"] = int(ep.point_cloud.shape[0])
    if len(set(lengths.values())) > 1:
        raise RecordingError(
            f"{where}: its streams disagree in length ({', '.join(f'{k} {v}' for k, v in lengths.items())}); "  # noqa: E501
            "every frame needs its action and state: re-export the episode, or drop it")
    bad = np.flatnonzero(~np.isfinite(np.asarray(ep.action, dtype=np.float64)).all(1))
    if bad.size:
        raise RecordingError(f"{where}: NaN/inf actions at frames {bad[:5].tolist()}"
                             f"{' ...' if bad.size > 5 else ''}; repair or drop those frames "
                             "before importing (nothing was written)")
    if ep.state is not None and not np.isfinite(ep.state).all():
        raise RecordingError(f"{where}: NaN/inf robot state; repair it before importing")
    try:
        layout.check(ep.action, source=where)
    except ValueError as err:
        raise RecordingError(str(err)) from None
    if ep.point_cloud is None:
        if calibration is None:
            raise RecordingError(f"{where}: depth needs a calibration file (--calibration)")
        missing = [c.name for c in calibration.cameras if c.name not in ep.depth]
        if missing:
            raise RecordingError(
                f"{where}: no depth for camera(s) {missing} of {cal_file or 'the calibration'} "
                f"(recorded: {sorted(ep.depth)}); set each camera's `key` to its dataset feature")
        for cal in calibration.cameras:
            check_depth_units(ep.depth[cal.name][: min(ep.length, 8)], cal, source=where,
                              calibration_file=cal_file)


def _episode_steps(ep: RecordedEpisode, builder: CloudBuilder | None, settings: ImportSettings,
                   calibration: Calibration | None) -> TensorDict:
    """The demonstration steps of one checked episode (the collected demos' keys)."""
    n = ep.length
    if ep.point_cloud is not None and builder is None:
        clouds, counts = _sample_given_clouds(ep, settings)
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
    if settings.store_depth and calibration is not None and ep.depth:
        cal = calibration.cameras[0]
        td.set(keys.DEPTH, torch.from_numpy(cal.to_metres(ep.depth[cal.name])))
    if settings.store_pixels and calibration is not None and ep.rgb:
        first = calibration.cameras[0].name
        if first in ep.rgb:
            td.set(keys.PIXELS, torch.from_numpy(np.ascontiguousarray(ep.rgb[first])))
    return td


def sample_recorded_cloud(points: np.ndarray | torch.Tensor, num_points: int, *,
                          crop_low: Sequence[float] | None, crop_high: Sequence[float] | None,
                          fps_method: str = "bucket") -> tuple[torch.Tensor, torch.Tensor]:
    """A cloud recorded as points ``(P, 3 or more)`` (DP3): xyz cropped to the box (when
    given), then FPS to ``num_points``, with the simulator stack's transforms. Returns
    ``((num_points, 3), (1,) valid point count)``."""
    from lift3d_rl.envs.transforms import CropBox, FarthestPointSample

    pts = torch.as_tensor(np.asarray(points[..., :3], dtype=np.float32))
    if crop_low is not None and crop_high is not None:
        pts = CropBox(crop_low, crop_high)(
            TensorDict({keys.POINT_CLOUD: pts})).get(keys.POINT_CLOUD)
    td = FarthestPointSample(num_points, companion_keys=(), method=fps_method)(
        TensorDict({keys.POINT_CLOUD: pts}))
    return td.get(keys.POINT_CLOUD), td.get(keys.NUM_VALID_POINTS)


def _sample_given_clouds(ep: RecordedEpisode, settings: ImportSettings
                         ) -> tuple[torch.Tensor, torch.Tensor]:
    """Clouds recorded as points (DP3): crop, then FPS to ``num_points`` (same transforms)."""
    assert ep.point_cloud is not None
    outs = [sample_recorded_cloud(p, settings.num_points, crop_low=settings.crop_low,
                                  crop_high=settings.crop_high, fps_method=settings.fps_method)
            for p in np.asarray(ep.point_cloud)]
    return torch.stack([c for c, _ in outs]), torch.stack([n for _, n in outs])


def _held_out(indices: Sequence[int], settings: ImportSettings) -> set[int]:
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
    from tqdm.auto import tqdm

    dst = Path(dst)
    if dst.exists() and not overwrite:
        raise FileExistsError(f"{dst} already exists; pass --overwrite to replace it (or pick "
                              "another --out)")
    if (settings.crop_low is None) != (settings.crop_high is None):
        raise RecordingError("give both crop_low and crop_high (--crop-low/--crop-high), or "
                             "neither")
    cal_file = calibration.source if calibration is not None else None
    # One pass, episode by episode: check it, then convert it (only its clouds are kept,
    # not its depth frames); nothing is written until every episode has passed.
    builder: CloudBuilder | None = None
    converted: list[tuple[int, TensorDict]] = []
    tasks: list[str] = []
    dims: set[tuple[int, int]] = set()
    for ep in tqdm(episodes, desc=f"import {dst.name}", disable=not progress):
        _check_episode(ep, calibration, settings.actions, cal_file)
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
    if not converted:
        raise RecordingError(f"{source.get('path', 'the recording')} holds no episodes")
    val_ids = _held_out([i for i, _ in converted], settings)
    parts: dict[str, list[TensorDict]] = {"train": [], "val": []}
    for index, td in converted:
        parts["val" if index in val_ids else "train"].append(td)
    splits = {k: cast(TensorDict, torch.cat(v, 0)) for k, v in parts.items() if v}
    layout = settings.actions
    a_dim = int(splits["train"].get(keys.ACTION).shape[-1])
    stats = ActionStats.fit(splits["train"].get(keys.ACTION),
                            normalization=settings.normalization,
                            identity_dims=range(3, 9) if layout.is_pose else ())
    crop_low, crop_high = _workspace(settings, splits["train"])
    state = splits["train"].get(keys.ROBOT_STATE, None)
    state_dim = 0 if state is None else int(state.shape[-1])
    name = settings.task or next((t for t in tasks if t), "") or Path(
        str(source.get("path", dst.name))).name
    camera = "+".join(calibration.names) if calibration is not None else "recorded"
    meta = {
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
        "max_episode_steps": max(int(td.batch_size[0]) for _, td in converted),
        "settings": {"val_episodes": settings.val_episodes, "val_fraction": settings.val_fraction,
                     "val_episode_ids": settings.val_episode_ids,
                     "seed": settings.seed, "normalization": settings.normalization,
                     "fps_method": settings.fps_method},
        "keys": {".".join(k) if isinstance(k, tuple) else k:
                 {"shape": list(splits["train"].get(k).shape[1:]),
                  "dtype": str(splits["train"].get(k).dtype).removeprefix("torch.")}
                 for k in sorted(splits["train"].keys(True, True), key=str)},
    }
    return write_dataset(dst, splits, meta)


def _workspace(settings: ImportSettings, train: TensorDict) -> tuple[list[float], list[float]]:
    """The crop box, or (no crop given) the training clouds' bounds padded by 5 %: the
    box the ``workspace`` point normalisation maps to ``[-1, 1]^3``."""
    if settings.crop_low is not None and settings.crop_high is not None:
        return [float(v) for v in settings.crop_low], [float(v) for v in settings.crop_high]
    pts = train.get(keys.POINT_CLOUD).reshape(-1, 3)
    lo, hi = pts.amin(0), pts.amax(0)
    pad = (hi - lo).clamp_min(1e-3) * 0.05
    return (lo - pad).tolist(), (hi + pad).tolist()


@dataclass
class RealDataset:
    """An imported dataset loaded for training (see :func:`load_real_dataset`).

    Attributes:
        path: its directory.
        meta: its metadata.
        train, val: the splits (``val`` has batch size 0 when none was held out).
        layout: the recorded action layout.
        stats: per-dimension action stats of the training split.
    """

    path: Path
    meta: dict[str, Any]
    train: TensorDict
    val: TensorDict
    layout: ActionLayout
    stats: ActionStats

    def env_config(self) -> EnvConfig:
        """The :class:`EnvConfig` the encoders read (points, workspace box; no simulator).

        Every field a suite would fill in is set from the dataset, so no suite default is
        read; ``suite`` only has to name a registered suite and is not used otherwise.
        """
        m = self.meta
        state_dim = (m["specs"]["robot_state"]["shape"] or [0])[0]
        return EnvConfig(suite="metaworld", task=m["task"], camera=m["camera"],
                         num_points=int(m["num_points"]), crop_low=list(m["crop_low"]),
                         crop_high=list(m["crop_high"]),
                         max_episode_steps=int(m["max_episode_steps"]),
                         robot_state_indices=list(range(state_dim)),
                         image_size=int(self.train.get(keys.DEPTH).shape[-1])
                         if keys.DEPTH in self.train.keys() else 224)

    def specs(self) -> Any:
        from lift3d_rl.envs.suite import EnvSpecs

        return EnvSpecs.from_dict(self.meta["specs"])

    def setup(self) -> RecordingSetup:
        """What a policy trained on this dataset needs to act on new frames."""
        return RecordingSetup.from_meta(self.meta, self.path)


SETUP_VERSION = 1


@dataclass(frozen=True)
class RecordingSetup:
    """An imported recording's setup: what a policy trained on it needs on the robot.

    Training stores it in every checkpoint (:func:`~lift3d_rl.training.offline.train_offline`),
    so a run deploys without its dataset: :meth:`cloud_builder` turns new depth frames
    into clouds with the importer's own :class:`CloudBuilder` (same cameras, units, crop,
    point count and FPS method), :meth:`sample_points` does the same for recorded clouds,
    and the action layout and stats give the actions their physical meaning.

    Attributes:
        task: the dataset's name.
        frame: the frame of the clouds (``world``: the robot base; ``camera``; for recorded
            clouds what ``--frame`` said).
        calibration: every camera (intrinsics, pose, depth units and range), or None for
            recordings made of clouds.
        num_points: points per cloud.
        crop_low, crop_high: the importer's crop box (None: no crop was given).
        workspace_low, workspace_high: the box the ``workspace`` point normalisation maps
            to ``[-1, 1]^3`` (the crop box, or the training clouds' padded bounds).
        fps_method: the importer's FPS method.
        layout: the recorded action columns.
        stats: the training split's per-dimension action stats.
        action_names: names of the training representation's dimensions.
        specs: the policy's sizes (:meth:`~lift3d_rl.envs.EnvSpecs.to_dict` layout).
        state_key: the recorded robot-state feature (None: unknown or no state).
        source: where the recording came from (format, path, ...).
        dataset: the dataset directory at training time (for messages only).
    """

    task: str
    frame: str
    calibration: Calibration | None
    num_points: int
    crop_low: list[float] | None
    crop_high: list[float] | None
    workspace_low: list[float]
    workspace_high: list[float]
    fps_method: str
    layout: ActionLayout
    stats: ActionStats
    action_names: list[str]
    specs: dict[str, Any]
    state_key: str | None = None
    source: dict[str, Any] = field(default_factory=dict)
    dataset: str = ""

    @classmethod
    def from_meta(cls, meta: dict[str, Any], path: str | os.PathLike = "") -> RecordingSetup:
        """From an imported dataset's metadata."""
        given = bool(meta.get("crop_given", True))
        cal = meta.get("calibration")
        source = dict(meta.get("source") or {})
        return cls(
            task=str(meta["task"]), frame=str(meta.get("frame", "unknown")),
            calibration=None if cal is None else Calibration.from_dict(
                cal, source=f"the calibration of {path or meta['task']}"),
            num_points=int(meta["num_points"]),
            crop_low=[float(v) for v in meta["crop_low"]] if given else None,
            crop_high=[float(v) for v in meta["crop_high"]] if given else None,
            workspace_low=[float(v) for v in meta["crop_low"]],
            workspace_high=[float(v) for v in meta["crop_high"]],
            fps_method=str(meta.get("settings", {}).get("fps_method", "bucket")),
            layout=ActionLayout.from_dict(meta["actions"]["layout"]),
            stats=ActionStats.from_dict(meta["actions"]["stats"]),
            action_names=[str(n) for n in meta["actions"]["names"]],
            specs=meta["specs"], state_key=source.get("state_key"), source=source,
            dataset=str(path))

    def to_dict(self) -> dict[str, Any]:
        """Plain containers (JSON, a checkpoint payload)."""
        return {
            "version": SETUP_VERSION, "task": self.task, "frame": self.frame,
            "calibration": None if self.calibration is None else self.calibration.to_dict(),
            "num_points": self.num_points, "crop_low": self.crop_low, "crop_high": self.crop_high,
            "workspace_low": self.workspace_low, "workspace_high": self.workspace_high,
            "fps_method": self.fps_method, "layout": self.layout.to_dict(),
            "stats": self.stats.to_dict(), "action_names": list(self.action_names),
            "specs": self.specs, "state_key": self.state_key, "source": self.source,
            "dataset": self.dataset}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RecordingSetup:
        """Inverse of :meth:`to_dict`.

        Raises:
            DatasetError: a setup written by a newer lift3d_rl.
        """
        version = d.get("version")
        if version != SETUP_VERSION:
            raise DatasetError(f"recording setup version {version!r}; this lift3d_rl reads "
                               f"version {SETUP_VERSION} (upgrade lift3d_rl)")
        cal = d.get("calibration")
        return cls(
            task=d["task"], frame=d["frame"],
            calibration=None if cal is None else Calibration.from_dict(
                cal, source=f"the recorded calibration of {d['task']}"),
            num_points=int(d["num_points"]), crop_low=d["crop_low"], crop_high=d["crop_high"],
            workspace_low=d["workspace_low"], workspace_high=d["workspace_high"],
            fps_method=d["fps_method"], layout=ActionLayout.from_dict(d["layout"]),
            stats=ActionStats.from_dict(d["stats"]), action_names=list(d["action_names"]),
            specs=d["specs"], state_key=d.get("state_key"), source=dict(d.get("source") or {}),
            dataset=str(d.get("dataset", "")))

    def env_specs(self) -> Any:
        from lift3d_rl.envs.suite import EnvSpecs

        return EnvSpecs.from_dict(self.specs)

    def cloud_builder(self, calibration: Calibration | None = None) -> CloudBuilder:
        """The importer's :class:`CloudBuilder` for these cameras (or ``calibration``'s)."""
        cal = calibration if calibration is not None else self.calibration
        if cal is None:
            raise RecordingError(f"{self.task} was recorded as point clouds, without a camera "
                                 "calibration: give point clouds, or a calibration")
        return CloudBuilder(cal, self.num_points, crop_low=self.crop_low,
                            crop_high=self.crop_high, fps_method=self.fps_method)

    def sample_points(self, points: np.ndarray | torch.Tensor
                      ) -> tuple[torch.Tensor, torch.Tensor]:
        """A ready cloud ``(P, 3)`` as the importer samples recorded clouds."""
        return sample_recorded_cloud(points, self.num_points, crop_low=self.crop_low,
                                     crop_high=self.crop_high, fps_method=self.fps_method)


def load_real_dataset(path: str | os.PathLike, *, verify: bool = True) -> RealDataset:
    """Read an imported dataset (checksums verified with ``verify``).

    Raises:
        DatasetNotFoundError: nothing at ``path`` (the message names the importers).
        DatasetCorruptedError: incomplete, damaged or another format version.
        DatasetError: a demonstration dataset that is not an imported recording.
    """
    path = Path(path)
    command = ("python -m lift3d_rl.data.import_lerobot SRC --calibration CAL --out "
               f"{path} (or lift3d_rl.data.import_zarr)")
    if not (path / METADATA_FILE).exists() and not path.is_dir():
        raise DatasetNotFoundError(f"no imported dataset at {path}; import it first: {command}")
    meta = read_metadata(path, command=command, what="imported dataset")
    if meta.get("suite") != SUITE or "actions" not in meta:
        raise DatasetError(f"{path} is a {meta.get('suite')!r} demonstration dataset, not an "
                           "imported recording; train on it with recipes/bc_metaworld.py")
    verify_files(path, meta, verify=verify, redo=f"delete it and import again: {command}")
    train = load_split_dir(path, "train").clone()
    val = (load_split_dir(path, "val").clone() if "val" in meta["splits"]
           else train[:0].clone())
    return RealDataset(path, meta, train, val, ActionLayout.from_dict(meta["actions"]["layout"]),
                       ActionStats.from_dict(meta["actions"]["stats"]))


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
