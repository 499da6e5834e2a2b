"""Write episodes as a LeRobot dataset on disk, depth stored the way LeRobot records it.

The layout is what LeRobot 0.6's own writer produces and its ``LeRobotDataset`` reads
(``scripts/check_with_lerobot.py`` opens every layout with it): ``meta/info.json`` with
integer ``fps``, ``total_tasks`` and each depth feature marked ``info.is_depth_map`` with
its ``depth_unit``; ``meta/tasks.parquet`` indexed by the task text; ``meta/stats.json``;
per-episode rows in ``meta/episodes/``.

Depth in metres is quantised to ``uint16`` units of ``depth_scale`` (millimetres by
default, RealSense's format); readings that are missing, non-positive or at least
``max_depth`` become 0 (no reading). It is stored as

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
import io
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
from lift3d_rl.data.lerobot.reader import DEPTH_CODE_MAX
from lift3d_rl.data.recordings.episodes import RecordedEpisode

__all__ = ["DEPTH_FORMATS", "LEROBOT_DEPTH_VIDEO", "depth_codes", "quantize_depth",
           "write_lerobot"]

DEPTH_FORMATS = ("png", "tiff", "video", "array")
VERSIONS = ("v2.1", "v3.0")
LEROBOT_DEPTH_VIDEO: Mapping[str, Any] = {"depth_min": 0.01, "depth_max": 10.0, "shift": 3.5,
                                          "use_log": True}
"""LeRobot 0.6's default depth quantisation (``configs/video.py::DepthEncoderConfig``)."""
_QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)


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


def depth_codes(depth_m: np.ndarray, depth_min: float, depth_max: float, shift: float = 0.0,
                use_log: bool = True) -> np.ndarray:
    """Depth (metres; 0 = no reading) -> LeRobot's 12-bit codes (``uint16`` 0..4095).

    The inverse of :meth:`lift3d_rl.data.lerobot.reader.DepthEncoding.to_stored`: the
    depth's place between ``depth_min`` and ``depth_max`` (on a log scale of depth +
    ``shift`` when ``use_log``), rounded to one of 4096 codes; 0 and everything at or
    below ``depth_min`` is code 0.
    """
    d = np.asarray(depth_m, dtype=np.float64)
    if use_log:
        low, high = math.log(depth_min + shift), math.log(depth_max + shift)
        with np.errstate(divide="ignore", invalid="ignore"):
            norm = (np.log(np.maximum(d + shift, 1e-12)) - low) / (high - low)
    else:
        norm = (d - depth_min) / (depth_max - depth_min)
    return np.rint(np.nan_to_num(norm, nan=0.0) * DEPTH_CODE_MAX).clip(
        0, DEPTH_CODE_MAX).astype(np.uint16)


def _image_bytes(array: np.ndarray, fmt: str) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format=fmt.upper())
    return buf.getvalue()


def _write_video(path: Path, frames: np.ndarray, fps: int, *, depth: bool) -> None:
    """RGB: H.264 (qp 0); depth codes: HEVC gray12le lossless, as LeRobot encodes depth."""
    import imageio_ffmpeg

    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1:3]
    if depth:
        writer = imageio_ffmpeg.write_frames(
            str(path), (w, h), fps=fps, codec="libx265", pix_fmt_in="gray12le",
            pix_fmt_out="gray12le", macro_block_size=1,
            output_params=["-x265-params", "lossless=1:log-level=error"])
    else:
        writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, codec="libx264",
                                             pix_fmt_out="yuv420p", macro_block_size=1,
                                             output_params=["-qp", "0"])
    try:
        writer.send(None)
        for f in frames:
            writer.send(np.ascontiguousarray(f))
        writer.close()
    except (OSError, RuntimeError) as err:
        if not depth:
            raise
        raise RuntimeError(
            f"{path}: the ffmpeg of imageio-ffmpeg ({imageio_ffmpeg.get_ffmpeg_exe()}) could not "
            "encode the depth video as LeRobot does (HEVC gray12le, libx265 lossless): "
            "upgrade imageio-ffmpeg (its bundled ffmpeg has libx265) or export with "
            f"depth_format='tiff' ({type(err).__name__}: {str(err)[-300:]})") from err


def _video_info(h: int, w: int, fps: int, *, depth: bool,
                quant: Mapping[str, Any] | None = None) -> dict[str, Any]:
    info: dict[str, Any] = {
        "video.height": h, "video.width": w, "video.codec": "hevc" if depth else "h264",
        "video.pix_fmt": "gray12le" if depth else "yuv420p", "video.fps": fps,
        "video.channels": 1 if depth else 3, "has_audio": False, "is_depth_map": depth}
    if depth:
        info.update({"depth_unit": "mm", "video.extra_options": {"x265-params": "lossless=1"}})
        info.update({f"video.{k}": quant[k] for k in ("depth_min", "depth_max", "shift",
                                                      "use_log")} if quant else {})
    return info


def _stats(values: np.ndarray, *, image: bool, rgb: bool) -> dict[str, list]:
    """LeRobot's per-feature statistics; images per channel, shaped ``(C, 1, 1)``."""
    v = np.asarray(values, dtype=np.float64)
    if image:  # (N, H, W, C) -> per channel, RGB scaled to [0, 1] as LeRobot does
        v = v.reshape(-1, v.shape[-1]) / (255.0 if rgb else 1.0)
    else:
        v = v.reshape(len(v), -1)

    def shape(x: np.ndarray) -> list:
        return (x.reshape(-1, 1, 1) if image else x).tolist()

    out = {"min": shape(v.min(0)), "max": shape(v.max(0)), "mean": shape(v.mean(0)),
           "std": shape(v.std(0)), "count": [int(len(values))]}
    for q in _QUANTILES:
        out[f"q{round(q * 100):02d}"] = shape(np.quantile(v, q, axis=0))
    return out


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


def _write_tasks(path: Path, tasks: Sequence[str]) -> None:
    """``meta/tasks.parquet``: ``task_index`` by task text (the pandas index LeRobot reads)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    pandas_meta = {"index_columns": ["task"], "column_indexes": [], "columns": [
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
         "numpy_type": "int64", "metadata": None},
        {"name": "task", "field_name": "task", "pandas_type": "unicode",
         "numpy_type": "object", "metadata": None}], "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.0"}
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()),
                      "task": pa.array(list(tasks), pa.string())})
    pq.write_table(table.replace_schema_metadata({"pandas": json.dumps(pandas_meta)}), path)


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
    import pyarrow as pa
    import pyarrow.parquet as pq

    if version not in VERSIONS or depth_format not in DEPTH_FORMATS:
        raise ValueError(f"version must be one of {VERSIONS} and depth_format one of "
                         f"{DEPTH_FORMATS}; got {version!r}, {depth_format!r}")
    if float(fps) != int(fps) or int(fps) < 1:
        raise ValueError(f"fps must be a positive integer (LeRobot stores it as one); got {fps}")
    fps = int(fps)
    quant = {**LEROBOT_DEPTH_VIDEO, **(depth_video or {})}
    if set(quant) != set(LEROBOT_DEPTH_VIDEO) or not 0 <= quant["depth_min"] < quant["depth_max"]:
        raise ValueError(f"depth_video takes {sorted(LEROBOT_DEPTH_VIDEO)} with 0 <= depth_min "
                         f"< depth_max (metres); got {dict(depth_video or {})}")
    root = Path(root)
    if root.exists():
        raise FileExistsError(f"{root} exists; pick another path (an existing directory is "
                              "never replaced)")
    if not episodes:
        raise ValueError("no episodes to write")
    cams = tuple(dataclasses.replace(
        c, key=c.key or f"observation.images.{c.name}_depth",
        rgb_key=(c.rgb_key or f"observation.images.{c.name}")
        if all(c.name in ep.rgb for ep in episodes) else None) for c in calibration.cameras)
    calibration = dataclasses.replace(calibration, cameras=cams)
    video = depth_format == "video"
    tmp = root.parent / f".{root.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        tmp.mkdir(parents=True)
        tasks = sorted({ep.task for ep in episodes})
        task_index = {t: i for i, t in enumerate(tasks)}
        rgb_keys = {c.name: str(c.rgb_key) for c in cams if c.rgb_key}
        features: dict[str, Any] = {
            action_key: {"dtype": "float32", "shape": [int(episodes[0].action.shape[1])],
                         "names": None},
        }
        if episodes[0].state is not None:
            features[state_key] = {"dtype": "float32", "shape": [int(episodes[0].state.shape[1])],
                                   "names": None}
        image_kind = "video" if video else "image"
        for c in cams:
            info = (_video_info(c.height, c.width, fps, depth=True, quant=quant) if video
                    else {"is_depth_map": True, "depth_unit": "mm"})
            features[str(c.key)] = {"dtype": "uint16" if depth_format == "array" else image_kind,
                                    "shape": [c.height, c.width, 1],
                                    "names": ["height", "width", "channels"], "info": info}
            if c.name in rgb_keys:
                features[rgb_keys[c.name]] = {
                    "dtype": image_kind, "shape": [c.height, c.width, 3],
                    "names": ["height", "width", "channels"],
                    "info": (_video_info(c.height, c.width, fps, depth=False) if video
                             else {"is_depth_map": False})}
        calib_values = _calibration_values(cams) if calibration_features else {}
        for key, value in calib_values.items():
            features[key] = {"dtype": "float32", "shape": [len(value)], "names": None}
        for name, dtype in (("timestamp", "float32"), ("frame_index", "int64"),
                            ("episode_index", "int64"), ("index", "int64"),
                            ("task_index", "int64")):
            features[name] = {"dtype": dtype, "shape": [1], "names": None}
        tables, ep_rows, g = [], [], 0
        video_frames: dict[str, list[np.ndarray]] = {}
        series: dict[str, list[np.ndarray]] = {}  # every feature's frames, for the stats
        ep_stats: list[dict[str, Any]] = []
        for e, ep in enumerate(episodes):
            n = ep.length
            cols: dict[str, Any] = {
                action_key: list(np.asarray(ep.action, dtype=np.float32)),
                "timestamp": (np.arange(n) / fps).astype(np.float32),
                "frame_index": np.arange(n), "episode_index": np.full(n, e),
                "index": np.arange(g, g + n), "task_index": np.full(n, task_index[ep.task]),
            }
            if ep.state is not None:
                cols[state_key] = list(np.asarray(ep.state, dtype=np.float32))
            for key, value in calib_values.items():
                cols[key] = [value] * n
            numeric = {k: np.asarray(v if not isinstance(v, list) else np.stack(v))
                       for k, v in cols.items()}
            stats_e = {k: _stats(v, image=False, rgb=False) for k, v in numeric.items()}
            row: dict[str, Any] = {"episode_index": e, "tasks": [ep.task], "length": n,
                                   "dataset_from_index": g, "dataset_to_index": g + n}
            for c in cams:
                raw = (quantize_depth(ep.depth[c.name], c.depth_scale, max_depth)
                       if depth_in_metres else np.asarray(ep.depth[c.name], np.uint16))
                streams: list[tuple[str, np.ndarray, bool]] = [(str(c.key), raw, True)]
                if c.name in rgb_keys:
                    streams.append((rgb_keys[c.name], np.asarray(ep.rgb[c.name], np.uint8), False))
                for key, frames, is_depth in streams:
                    img = frames[..., None] if is_depth else frames
                    stats_e[key] = _stats(img, image=True, rgb=not is_depth)
                    series.setdefault(key, []).append(img)
                    if video:  # LeRobot's depth video: codes of the "mm" units
                        payload = (depth_codes(frames * 0.001, quant["depth_min"],
                                               quant["depth_max"], quant["shift"],
                                               bool(quant["use_log"])) if is_depth else frames)
                        if version == "v2.1":
                            _write_video(tmp / f"videos/chunk-000/{key}/episode_{e:06d}.mp4",
                                         payload, fps, depth=is_depth)
                        else:
                            start = sum(len(f) for f in video_frames.get(key, []))
                            video_frames.setdefault(key, []).append(payload)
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
            for k, v in numeric.items():
                series.setdefault(k, []).append(v)
            ep_stats.append(stats_e)
            table = pa.table(cols)
            if version == "v2.1":
                path = tmp / f"data/chunk-000/episode_{e:06d}.parquet"
                path.parent.mkdir(parents=True, exist_ok=True)
                pq.write_table(table, path)
            else:
                tables.append(table)
                row.update({"data/chunk_index": 0, "data/file_index": 0,
                            "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
                row.update({f"stats/{k}/{s}": v for k, st in stats_e.items()
                            for s, v in st.items()})
            ep_rows.append(row)
            g += n
        meta = tmp / "meta"
        meta.mkdir(parents=True, exist_ok=True)
        image_keys = {k for k, f in features.items() if f["dtype"] in ("image", "video")}
        stats = {k: _stats(np.concatenate(v), image=k in image_keys,
                           rgb=k in image_keys and not features[k].get("info", {})
                           .get("is_depth_map")) for k, v in series.items()}
        (meta / "stats.json").write_text(json.dumps(stats, indent=2))
        if version == "v3.0":
            (tmp / "data/chunk-000").mkdir(parents=True)
            pq.write_table(pa.concat_tables(tables), tmp / "data/chunk-000/file-000.parquet")
            for key, parts in video_frames.items():
                _write_video(tmp / f"videos/{key}/chunk-000/file-000.mp4",
                             np.concatenate(parts), fps,
                             depth=bool(features[key]["info"].get("is_depth_map")))
            (meta / "episodes/chunk-000").mkdir(parents=True)
            names = list(ep_rows[0])
            pq.write_table(pa.table({k: [r[k] for r in ep_rows] for k in names}),
                           meta / "episodes/chunk-000/file-000.parquet")
            _write_tasks(meta / "tasks.parquet", tasks)
            data_path = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
            video_path = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
        else:
            (meta / "episodes.jsonl").write_text(
                "\n".join(json.dumps({k: r[k] for k in ("episode_index", "tasks", "length")})
                          for r in ep_rows) + "\n")
            (meta / "episodes_stats.jsonl").write_text(
                "\n".join(json.dumps({"episode_index": e, "stats": st})
                          for e, st in enumerate(ep_stats)) + "\n")
            (meta / "tasks.jsonl").write_text(
                "\n".join(json.dumps({"task_index": i, "task": t})
                          for i, t in enumerate(tasks)) + "\n")
            data_path = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
            video_path = ("videos/chunk-{episode_chunk:03d}/{video_key}/"
                          "episode_{episode_index:06d}.mp4")
        n_videos = sum(f["dtype"] == "video" for f in features.values())
        dataset_info: dict[str, Any] = {
            "codebase_version": version, "robot_type": None, "fps": fps,
            "total_episodes": len(episodes), "total_frames": g, "total_tasks": len(tasks),
            "chunks_size": 1000, "splits": {"train": f"0:{len(episodes)}"},
            "data_path": data_path, "video_path": video_path if video else None,
            "features": features}
        if version == "v2.1":
            dataset_info.update({"total_chunks": 1, "total_videos": n_videos * len(episodes)})
        else:
            dataset_info.update({"data_files_size_in_mb": 100, "video_files_size_in_mb": 200})
        (meta / "info.json").write_text(json.dumps(dataset_info, indent=2))
        calibration.save(meta / "calibration.yaml")
        os.replace(tmp, root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return root
