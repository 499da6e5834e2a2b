"""Write episodes as a LeRobot dataset on disk, depth stored the way a depth camera records it.

Depth in metres is quantised to ``uint16`` units of ``depth_scale`` (millimetres by
default, RealSense's format); readings that are missing, non-positive or at least
``max_depth`` become 0 (no reading). It is stored as 16-bit PNG or TIFF images in the
parquet tables, or as a lossless 16-bit video (FFV1, ``gray16le``). The cameras'
calibration goes to ``meta/calibration.yaml`` (:mod:`lift3d_rl.data.calibration`), which
:mod:`lift3d_rl.data.import_lerobot` reads by default.

Used to hand simulator demonstrations to LeRobot tooling, and by the tests, which export
MetaWorld episodes "as a robot would record them" and import them back.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lift3d_rl.data.calibration import Calibration, save_calibration
from lift3d_rl.data.real import RecordedEpisode

__all__ = ["DEPTH_FORMATS", "quantize_depth", "write_lerobot"]

DEPTH_FORMATS = ("png", "tiff", "video", "array")
VERSIONS = ("v2.1", "v3.0")


def quantize_depth(depth_m: np.ndarray, depth_scale: float = 0.001,
                   max_depth: float = math.inf) -> np.ndarray:
    """Metres -> ``uint16`` units (0 where there is no reading), rounded to nearest."""
    d = np.asarray(depth_m, dtype=np.float64)
    bad = ~np.isfinite(d) | (d <= 0) | (d >= max_depth)
    units = np.rint(np.where(bad, 0.0, d) / depth_scale)
    if units.max(initial=0) > 65535:
        raise ValueError(f"depth up to {units.max() * depth_scale:.3f} m does not fit uint16 "
                         f"with depth_scale {depth_scale}; pass max_depth or a larger scale")
    return units.astype(np.uint16)


def _image_bytes(array: np.ndarray, fmt: str) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format=fmt.upper())
    return buf.getvalue()


def _write_video(path: Path, frames: np.ndarray, fps: float, *, depth: bool) -> None:
    import imageio_ffmpeg

    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1:3]
    if depth:
        writer = imageio_ffmpeg.write_frames(
            str(path), (w, h), fps=fps, codec="ffv1", pix_fmt_in="gray16le",
            pix_fmt_out="gray16le", macro_block_size=1,
            output_params=["-strict", "experimental"])
    else:
        writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, codec="libx264",
                                             pix_fmt_out="yuv420p", macro_block_size=1,
                                             output_params=["-qp", "0"])
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()


def write_lerobot(
    root: str | os.PathLike,
    episodes: Sequence[RecordedEpisode],
    calibration: Calibration,
    *,
    version: str = "v2.1",
    depth_format: str = "png",
    fps: float = 10.0,
    max_depth: float = math.inf,
    depth_in_metres: bool = True,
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
        version: ``"v2.1"`` (one parquet/video per episode) or ``"v3.0"`` (one file for all).
        depth_format: one of :data:`DEPTH_FORMATS`.
        fps: frames per second (timestamps, videos).
        max_depth: readings at or beyond this (metres) are stored as 0.

    Returns:
        ``root``.
    """
    import dataclasses

    import pyarrow as pa
    import pyarrow.parquet as pq

    if version not in VERSIONS or depth_format not in DEPTH_FORMATS:
        raise ValueError(f"version in {VERSIONS}, depth_format in {DEPTH_FORMATS}")
    root = Path(root)
    if root.exists():
        raise FileExistsError(f"{root} exists; remove it or pick another path")
    cams = tuple(dataclasses.replace(
        c, key=c.key or f"observation.images.{c.name}_depth",
        rgb_key=(c.rgb_key or f"observation.images.{c.name}")
        if all(c.name in ep.rgb for ep in episodes) else None) for c in calibration.cameras)
    calibration = dataclasses.replace(calibration, cameras=cams)
    tmp = root.parent / f".{root.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        tmp.mkdir(parents=True)
        tasks = sorted({ep.task for ep in episodes})
        task_index = {t: i for i, t in enumerate(tasks)}
        rgb_keys = {c.name: str(c.rgb_key) for c in cams if c.rgb_key}
        features: dict[str, Any] = {
            "timestamp": {"dtype": "float32", "shape": [1]},
            "frame_index": {"dtype": "int64", "shape": [1]},
            "episode_index": {"dtype": "int64", "shape": [1]},
            "index": {"dtype": "int64", "shape": [1]},
            "task_index": {"dtype": "int64", "shape": [1]},
            action_key: {"dtype": "float32", "shape": [int(episodes[0].action.shape[1])]},
        }
        if episodes[0].state is not None:
            features[state_key] = {"dtype": "float32", "shape": [int(episodes[0].state.shape[1])]}
        for c in cams:
            kind = {"video": "video", "array": "uint16"}.get(depth_format, "image")
            info = ({"video.pix_fmt": "gray16le", "video.codec": "ffv1",
                     "video.is_depth_map": True} if kind == "video" else {})
            features[str(c.key)] = {"dtype": kind, "shape": [c.height, c.width, 1],
                                    "info": info}
            if c.name in rgb_keys:
                features[rgb_keys[c.name]] = {
                    "dtype": "video" if depth_format == "video" else "image",
                    "shape": [c.height, c.width, 3],
                    "info": {"video.pix_fmt": "yuv420p", "video.codec": "h264"}}
        tables, ep_rows, g = [], [], 0
        video_frames: dict[str, list[np.ndarray]] = {}
        for e, ep in enumerate(episodes):
            n = ep.length
            cols: dict[str, Any] = {
                "timestamp": (np.arange(n) / fps).astype(np.float32),
                "frame_index": np.arange(n), "episode_index": np.full(n, e),
                "index": np.arange(g, g + n), "task_index": np.full(n, task_index[ep.task]),
                action_key: list(np.asarray(ep.action, dtype=np.float32)),
            }
            if ep.state is not None:
                cols[state_key] = list(np.asarray(ep.state, dtype=np.float32))
            row: dict[str, Any] = {"episode_index": e, "length": n, "tasks": [ep.task]}
            for c in cams:
                raw = (quantize_depth(ep.depth[c.name], c.depth_scale, max_depth)
                       if depth_in_metres else np.asarray(ep.depth[c.name], np.uint16))
                streams: list[tuple[str, np.ndarray, bool]] = [(str(c.key), raw, True)]
                if c.name in rgb_keys:
                    streams.append((rgb_keys[c.name], np.asarray(ep.rgb[c.name], np.uint8), False))
                for key, frames, is_depth in streams:
                    if depth_format == "video":
                        if version == "v2.1":
                            _write_video(tmp / f"videos/chunk-000/{key}/episode_{e:06d}.mp4",
                                         frames, fps, depth=is_depth)
                        else:
                            start = sum(len(f) for f in video_frames.get(key, []))
                            video_frames.setdefault(key, []).append(frames)
                            row.update({f"videos/{key}/chunk_index": 0,
                                        f"videos/{key}/file_index": 0,
                                        f"videos/{key}/from_timestamp": start / fps,
                                        f"videos/{key}/to_timestamp": (start + n) / fps})
                    elif depth_format == "array" and is_depth:
                        cols[key] = [f[..., None].tolist() for f in frames]
                    else:
                        fmt = "tiff" if depth_format == "tiff" and is_depth else "png"
                        cols[key] = [{"bytes": _image_bytes(f, fmt), "path": None}
                                     for f in frames]
            table = pa.table(cols)
            if version == "v2.1":
                path = tmp / f"data/chunk-000/episode_{e:06d}.parquet"
                path.parent.mkdir(parents=True, exist_ok=True)
                pq.write_table(table, path)
            else:
                tables.append(table)
                row.update({"data/chunk_index": 0, "data/file_index": 0})
            ep_rows.append(row)
            g += n
        meta = tmp / "meta"
        meta.mkdir(parents=True, exist_ok=True)
        if version == "v3.0":
            (tmp / "data/chunk-000").mkdir(parents=True)
            pq.write_table(pa.concat_tables(tables), tmp / "data/chunk-000/file-000.parquet")
            for key, parts in video_frames.items():
                is_depth = features[key]["dtype"] == "video" and key in {c.key for c in cams}
                _write_video(tmp / f"videos/{key}/chunk-000/file-000.mp4",
                             np.concatenate(parts), fps, depth=is_depth)
            (meta / "episodes/chunk-000").mkdir(parents=True)
            names = list(ep_rows[0])
            pq.write_table(pa.table({k: [r[k] for r in ep_rows] for k in names}),
                           meta / "episodes/chunk-000/file-000.parquet")
            pq.write_table(pa.table({"task_index": list(range(len(tasks))), "task": tasks}),
                           meta / "tasks.parquet")
            data_path = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
            video_path = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
        else:
            (meta / "episodes.jsonl").write_text(
                "\n".join(json.dumps({k: r[k] for k in ("episode_index", "tasks", "length")})
                          for r in ep_rows) + "\n")
            (meta / "tasks.jsonl").write_text(
                "\n".join(json.dumps({"task_index": i, "task": t})
                          for i, t in enumerate(tasks)) + "\n")
            data_path = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
            video_path = ("videos/chunk-{episode_chunk:03d}/{video_key}/"
                          "episode_{episode_index:06d}.mp4")
        info = {"codebase_version": version, "fps": fps, "chunks_size": 1000,
                "total_episodes": len(episodes), "total_frames": g, "data_path": data_path,
                "video_path": video_path if depth_format == "video" else None,
                "features": features}
        (meta / "info.json").write_text(json.dumps(info, indent=2))
        save_calibration(calibration, meta / "calibration.yaml")
        os.replace(tmp, root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return root
