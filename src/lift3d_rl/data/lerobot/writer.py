"""Write episodes as a LeRobot dataset on disk, depth stored the way LeRobot records it.

The layout is what LeRobot 0.6's own writer produces and its ``LeRobotDataset`` reads
(``scripts/check_with_lerobot.py`` opens every layout with it): ``meta/info.json`` with
integer ``fps``, ``total_tasks`` and each depth feature marked ``info.is_depth_map`` with
its ``depth_unit``; ``meta/tasks.parquet`` indexed by the task text; ``meta/stats.json``;
per-episode rows in ``meta/episodes/``.

Depth in metres is quantised to ``uint16`` units of ``depth_scale`` (millimetres by
default, RealSense's format); readings that are missing, non-positive or at least
``max_depth`` become 0 (no reading); the conversions are
:mod:`lift3d_rl.data.lerobot.depth`'s. It is stored as

* ``tiff`` / ``png``: 16-bit images in the parquet tables (lossless; LeRobot writes TIFF);
* ``video``: LeRobot's depth video -- the units quantised to 12-bit codes (log scale
  between ``depth_min`` and ``depth_max`` metres, shifted by ``shift``; LeRobot's defaults
  0.01, 10, 3.5) and encoded HEVC ``gray12le`` lossless (x265), the parameters recorded as
  ``video.depth_min`` ... ``video.use_log``. A code spans ~1.3 mm at 0.3 m and ~1.5 mm at
  1 m; ``depth_video={"use_log": False, "depth_min": .., "depth_max": ..}`` writes linear
  codes instead;
* ``array``: a plain uint16 column.

The cameras' calibration goes to ``meta/calibration.yaml``
(:mod:`lift3d_rl.cameras.rig`), which :mod:`lift3d_rl.data.lerobot.recordings` reads by
default: LeRobot itself records no intrinsics or extrinsics.

Used to hand simulator demonstrations to LeRobot tooling, and by the tests, which export
MetaWorld episodes "as a robot would record them" and import them back.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lift3d_rl.cameras import CameraRig
from lift3d_rl.data.lerobot.depth import LEROBOT_DEPTH_VIDEO, depth_codes, quantize_depth
from lift3d_rl.data.lerobot.media import (
    feature_stats,
    image_bytes,
    video_info,
    write_tasks,
    write_video,
)
from lift3d_rl.data.recordings.episodes import RecordedEpisode

__all__ = ["DEPTH_FORMATS", "write_lerobot"]

DEPTH_FORMATS = ("png", "tiff", "video", "array")
VERSIONS = ("v2.1", "v3.0")


def _calibration_values(cams: Sequence[Any]) -> dict[str, np.ndarray]:
    """``observation.intrinsics/extrinsics.<camera>`` values (OpenCV camera axes)."""
    out = {}
    for c in cams:
        pose = np.array(c.camera_to_world, dtype=np.float64)
        if c.convention != "opencv":
            pose[:3, :3] = pose[:3, :3] @ np.diag([1.0, -1.0, -1.0])
        out[f"observation.intrinsics.{c.name}"] = np.array([c.fx, c.fy, c.cx, c.cy], np.float32)
        out[f"observation.extrinsics.{c.name}"] = pose.reshape(-1).astype(np.float32)
    return out


@dataclasses.dataclass(frozen=True)
class _Layout:
    """How :func:`write_lerobot` stores the episodes: its arguments, checked."""

    version: str
    depth_format: str
    fps: int
    quant: Mapping[str, Any]  # the depth video's 12-bit quantisation
    max_depth: float
    depth_in_metres: bool
    state_key: str
    action_key: str

    @property
    def video(self) -> bool:
        return self.depth_format == "video"


def _layout(version: str, depth_format: str, fps: int, depth_video: Mapping[str, Any] | None,
            **rest: Any) -> _Layout:
    """The checked :class:`_Layout` (``ValueError`` naming what cannot be written)."""
    if version not in VERSIONS or depth_format not in DEPTH_FORMATS:
        raise ValueError(f"version must be one of {VERSIONS} and depth_format one of "
                         f"{DEPTH_FORMATS}; got {version!r}, {depth_format!r}")
    if float(fps) != int(fps) or int(fps) < 1:
        raise ValueError(f"fps must be a positive integer (LeRobot stores it as one); got {fps}")
    quant = {**LEROBOT_DEPTH_VIDEO, **(depth_video or {})}
    if set(quant) != set(LEROBOT_DEPTH_VIDEO) or not 0 <= quant["depth_min"] < quant["depth_max"]:
        raise ValueError(f"depth_video takes {sorted(LEROBOT_DEPTH_VIDEO)} with 0 <= depth_min "
                         f"< depth_max (metres); got {dict(depth_video or {})}")
    return _Layout(version=version, depth_format=depth_format, fps=int(fps), quant=quant, **rest)


def _named_features(calibration: CameraRig,
                    episodes: Sequence[RecordedEpisode]) -> CameraRig:
    """``calibration`` with every camera's depth ``key`` set (default
    ``observation.images.<name>_depth``) and its ``rgb_key`` where every episode has RGB."""
    cams = tuple(dataclasses.replace(
        c, key=c.key or f"observation.images.{c.name}_depth",
        rgb_key=(c.rgb_key or f"observation.images.{c.name}")
        if all(c.name in ep.rgb for ep in episodes) else None) for c in calibration.cameras)
    return dataclasses.replace(calibration, cameras=cams)


def _features(layout: _Layout, episodes: Sequence[RecordedEpisode], cams: Sequence[Any],
              calib_values: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """``info.json``'s ``features``: action, state, each camera's depth (and RGB), the
    calibration features, then LeRobot's index columns."""
    fps, video = layout.fps, layout.video
    features: dict[str, Any] = {
        layout.action_key: {"dtype": "float32", "shape": [int(episodes[0].action.shape[1])],
                            "names": None},
    }
    if episodes[0].state is not None:
        features[layout.state_key] = {"dtype": "float32",
                                      "shape": [int(episodes[0].state.shape[1])], "names": None}
    image_kind = "video" if video else "image"
    for c in cams:
        info = (video_info(c.height, c.width, fps, depth=True, quant=layout.quant) if video
                else {"is_depth_map": True, "depth_unit": "mm"})
        features[str(c.key)] = {
            "dtype": "uint16" if layout.depth_format == "array" else image_kind,
            "shape": [c.height, c.width, 1], "names": ["height", "width", "channels"],
            "info": info}
        if c.rgb_key:
            features[str(c.rgb_key)] = {
                "dtype": image_kind, "shape": [c.height, c.width, 3],
                "names": ["height", "width", "channels"],
                "info": (video_info(c.height, c.width, fps, depth=False) if video
                         else {"is_depth_map": False})}
    for key, value in calib_values.items():
        features[key] = {"dtype": "float32", "shape": [len(value)], "names": None}
    for name, dtype in (("timestamp", "float32"), ("frame_index", "int64"),
                        ("episode_index", "int64"), ("index", "int64"), ("task_index", "int64")):
        features[name] = {"dtype": dtype, "shape": [1], "names": None}
    return features


class _EpisodeWriter:
    """Writes the episodes' data under ``tmp`` one by one (v2.1: a parquet, and videos, per
    episode; v3.0: gathered for one file each) and keeps what ``meta/`` records of them."""

    def __init__(self, tmp: Path, layout: _Layout, cams: Sequence[Any],
                 calib_values: Mapping[str, np.ndarray], tasks: Sequence[str]) -> None:
        self.tmp, self.layout, self.cams, self.calib_values = tmp, layout, cams, calib_values
        self.task_index = {t: i for i, t in enumerate(tasks)}
        self.tables: list[Any] = []  # v3.0: each episode's table, concatenated at the end
        self.rows: list[dict[str, Any]] = []  # meta/episodes rows
        self.frames = 0  # frames written so far (the next episode's first ``index``)
        self.video_frames: dict[str, list[np.ndarray]] = {}  # v3.0: per video key
        self.series: dict[str, list[np.ndarray]] = {}  # every feature's frames, for the stats
        self.ep_stats: list[dict[str, Any]] = []

    def add(self, e: int, ep: RecordedEpisode) -> None:
        """Write episode ``e``."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        layout, n, g = self.layout, ep.length, self.frames
        cols: dict[str, Any] = {
            layout.action_key: list(np.asarray(ep.action, dtype=np.float32)),
            "timestamp": (np.arange(n) / layout.fps).astype(np.float32),
            "frame_index": np.arange(n), "episode_index": np.full(n, e),
            "index": np.arange(g, g + n), "task_index": np.full(n, self.task_index[ep.task]),
        }
        if ep.state is not None:
            cols[layout.state_key] = list(np.asarray(ep.state, dtype=np.float32))
        for key, value in self.calib_values.items():
            cols[key] = [value] * n
        numeric = {k: np.asarray(v if not isinstance(v, list) else np.stack(v))
                   for k, v in cols.items()}
        stats_e = {k: feature_stats(v, image=False, rgb=False) for k, v in numeric.items()}
        row: dict[str, Any] = {"episode_index": e, "tasks": [ep.task], "length": n,
                               "dataset_from_index": g, "dataset_to_index": g + n}
        for key, frames, is_depth in self._streams(ep):
            img = frames[..., None] if is_depth else frames
            stats_e[key] = feature_stats(img, image=True, rgb=not is_depth)
            self.series.setdefault(key, []).append(img)
            self._store_frames(e, key, frames, is_depth, cols, row)
        for k, v in numeric.items():
            self.series.setdefault(k, []).append(v)
        self.ep_stats.append(stats_e)
        table = pa.table(cols)
        if layout.version == "v2.1":
            path = self.tmp / f"data/chunk-000/episode_{e:06d}.parquet"
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(table, path)
        else:
            self.tables.append(table)
            row.update({"data/chunk_index": 0, "data/file_index": 0,
                        "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
            row.update({f"stats/{k}/{s}": v for k, st in stats_e.items() for s, v in st.items()})
        self.rows.append(row)
        self.frames += n

    def _streams(self, ep: RecordedEpisode) -> list[tuple[str, np.ndarray, bool]]:
        """``(feature key, frames, is depth)`` per camera: its depth units, then its RGB."""
        layout, out = self.layout, []
        for c in self.cams:
            raw = (quantize_depth(ep.depth[c.name], c.depth_scale, layout.max_depth)
                   if layout.depth_in_metres else np.asarray(ep.depth[c.name], np.uint16))
            out.append((str(c.key), raw, True))
            if c.rgb_key:
                out.append((str(c.rgb_key), np.asarray(ep.rgb[c.name], np.uint8), False))
        return out

    def _store_frames(self, e: int, key: str, frames: np.ndarray, is_depth: bool,
                      cols: dict[str, Any], row: dict[str, Any]) -> None:
        """One stream of episode ``e``: a video (v2.1: written now; v3.0: gathered, its
        span recorded in ``row``), or a column of images or depth arrays in ``cols``."""
        layout, fps, quant = self.layout, self.layout.fps, self.layout.quant
        if layout.video:  # LeRobot's depth video: codes of the "mm" units
            payload = (depth_codes(frames * 0.001, quant["depth_min"], quant["depth_max"],
                                   quant["shift"], bool(quant["use_log"]))
                       if is_depth else frames)
            if layout.version == "v2.1":
                write_video(self.tmp / f"videos/chunk-000/{key}/episode_{e:06d}.mp4",
                             payload, fps, depth=is_depth)
            else:
                start = sum(len(f) for f in self.video_frames.get(key, []))
                self.video_frames.setdefault(key, []).append(payload)
                row.update({f"videos/{key}/chunk_index": 0, f"videos/{key}/file_index": 0,
                            f"videos/{key}/from_timestamp": start / fps,
                            f"videos/{key}/to_timestamp": (start + row["length"]) / fps})
        elif layout.depth_format == "array" and is_depth:
            cols[key] = [f[..., None].tolist() for f in frames]
        else:
            fmt = "tiff" if layout.depth_format == "tiff" and is_depth else "png"
            cols[key] = [{"bytes": image_bytes(f, fmt), "path": None} for f in frames]


def _write_stats(meta: Path, w: _EpisodeWriter, features: Mapping[str, Any]) -> None:
    """``meta/stats.json``: every feature's statistics over all episodes."""
    image_keys = {k for k, f in features.items() if f["dtype"] in ("image", "video")}
    stats = {k: feature_stats(np.concatenate(v), image=k in image_keys,
                       rgb=k in image_keys and not features[k].get("info", {})
                       .get("is_depth_map")) for k, v in w.series.items()}
    (meta / "stats.json").write_text(json.dumps(stats, indent=2))


def _finish_v30(tmp: Path, w: _EpisodeWriter, features: Mapping[str, Any],
                tasks: Sequence[str]) -> tuple[str, str]:
    """v3.0's one data file, one video per key, episodes and tasks tables; the path
    templates of ``info.json``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    meta = tmp / "meta"
    (tmp / "data/chunk-000").mkdir(parents=True)
    pq.write_table(pa.concat_tables(w.tables), tmp / "data/chunk-000/file-000.parquet")
    for key, parts in w.video_frames.items():
        write_video(tmp / f"videos/{key}/chunk-000/file-000.mp4", np.concatenate(parts),
                     w.layout.fps, depth=bool(features[key]["info"].get("is_depth_map")))
    (meta / "episodes/chunk-000").mkdir(parents=True)
    names = list(w.rows[0])
    pq.write_table(pa.table({k: [r[k] for r in w.rows] for k in names}),
                   meta / "episodes/chunk-000/file-000.parquet")
    write_tasks(meta / "tasks.parquet", tasks)
    return ("data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4")


def _finish_v21(meta: Path, w: _EpisodeWriter, tasks: Sequence[str]) -> tuple[str, str]:
    """v2.1's episodes, episode stats and tasks as JSON lines; the path templates."""
    (meta / "episodes.jsonl").write_text(
        "\n".join(json.dumps({k: r[k] for k in ("episode_index", "tasks", "length")})
                  for r in w.rows) + "\n")
    (meta / "episodes_stats.jsonl").write_text(
        "\n".join(json.dumps({"episode_index": e, "stats": st})
                  for e, st in enumerate(w.ep_stats)) + "\n")
    (meta / "tasks.jsonl").write_text(
        "\n".join(json.dumps({"task_index": i, "task": t}) for i, t in enumerate(tasks)) + "\n")
    return ("data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
            "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4")


def _dataset_info(layout: _Layout, w: _EpisodeWriter, features: Mapping[str, Any],
                  tasks: Sequence[str], data_path: str, video_path: str) -> dict[str, Any]:
    """``meta/info.json``."""
    episodes = len(w.rows)
    info: dict[str, Any] = {
        "codebase_version": layout.version, "robot_type": None, "fps": layout.fps,
        "total_episodes": episodes, "total_frames": w.frames, "total_tasks": len(tasks),
        "chunks_size": 1000, "splits": {"train": f"0:{episodes}"},
        "data_path": data_path, "video_path": video_path if layout.video else None,
        "features": features}
    if layout.version == "v2.1":
        n_videos = sum(f["dtype"] == "video" for f in features.values())
        info.update({"total_chunks": 1, "total_videos": n_videos * episodes})
    else:
        info.update({"data_files_size_in_mb": 100, "video_files_size_in_mb": 200})
    return info


def write_lerobot(
    root: str | os.PathLike,
    episodes: Sequence[RecordedEpisode],
    calibration: CameraRig,
    *,
    version: str = "v3.0",
    depth_format: str = "png",
    fps: int = 10,
    max_depth: float = math.inf,
    depth_in_metres: bool = True,
    depth_video: Mapping[str, Any] | None = None,
    calibration_features: bool = False,
    state_key: str = "observation.state",
    action_key: str = "action",
) -> Path:
    """Write ``episodes`` as a LeRobot dataset at ``root`` (atomically: temp dir, rename).

    Args:
        root: the dataset directory (must not exist).
        episodes: ``depth`` per camera name of ``calibration`` (metres, or stored units
            with ``depth_in_metres=False``), optional ``rgb``, ``state``, ``action``, ``task``.
        calibration: the cameras; each one's ``key`` (default
            ``observation.images.<name>_depth``) names its depth feature, ``depth_scale``
            its units. Written to ``meta/calibration.yaml``.
        version: ``"v3.0"`` (LeRobot >= 0.4; one file for all episodes) or ``"v2.1"``
            (one parquet/video per episode; LeRobot 0.6 converts it with its
            ``convert_dataset_v21_to_v30``).
        depth_format: one of :data:`DEPTH_FORMATS`.
        fps: frames per second (an integer, as LeRobot records it).
        max_depth: readings at or beyond this (metres) are stored as 0.
        depth_video: the 12-bit quantisation of ``depth_format="video"`` (default
            :data:`LEROBOT_DEPTH_VIDEO`); missing keys take LeRobot's defaults.
        calibration_features: also record each camera as per-frame features
            ``observation.intrinsics.<name>`` (``[fx, fy, cx, cy]``) and
            ``observation.extrinsics.<name>`` (row-major 4x4 camera-to-world, OpenCV axes),
            the names of LeRobot's open DP3 pull request. LeRobot treats them as state
            features (a LeRobot policy would take them as inputs), hence off by default.

    Returns:
        ``root``.
    """
    layout = _layout(version, depth_format, fps, depth_video, max_depth=max_depth,
                     depth_in_metres=depth_in_metres, state_key=state_key, action_key=action_key)
    root = Path(root)
    if root.exists():
        raise FileExistsError(f"{root} exists; pick another path (an existing directory is "
                              "never replaced)")
    if not episodes:
        raise ValueError("no episodes to write")
    calibration = _named_features(calibration, episodes)
    tmp = root.parent / f".{root.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        tmp.mkdir(parents=True)
        _write_dataset(tmp, layout, episodes, calibration, calibration_features)
        os.replace(tmp, root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return root


def _write_dataset(tmp: Path, layout: _Layout, episodes: Sequence[RecordedEpisode],
                   calibration: CameraRig, calibration_features: bool) -> None:
    """Every file of the dataset, under ``tmp``: the episodes' data, then ``meta/``."""
    cams = calibration.cameras
    tasks = sorted({ep.task for ep in episodes})
    calib_values = _calibration_values(cams) if calibration_features else {}
    features = _features(layout, episodes, cams, calib_values)
    writer = _EpisodeWriter(tmp, layout, cams, calib_values, tasks)
    for e, ep in enumerate(episodes):
        writer.add(e, ep)
    meta = tmp / "meta"
    meta.mkdir(parents=True, exist_ok=True)
    _write_stats(meta, writer, features)
    data_path, video_path = (_finish_v30(tmp, writer, features, tasks)
                             if layout.version == "v3.0" else _finish_v21(meta, writer, tasks))
    info = _dataset_info(layout, writer, features, tasks, data_path, video_path)
    (meta / "info.json").write_text(json.dumps(info, indent=2))
    calibration.save(meta / "calibration.yaml")
