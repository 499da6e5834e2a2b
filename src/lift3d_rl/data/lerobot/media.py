"""The files of a LeRobot dataset that :mod:`lift3d_rl.data.lerobot.writer` writes: images
in the parquet, videos encoded as LeRobot encodes them, the features' statistics, the
tasks table.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["QUANTILES", "feature_stats", "image_bytes", "video_info", "write_tasks",
           "write_video"]

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # the quantiles of LeRobot's stats.json


def image_bytes(array: np.ndarray, fmt: str) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format=fmt.upper())
    return buf.getvalue()


def write_video(path: Path, frames: np.ndarray, fps: int, *, depth: bool) -> None:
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


def video_info(h: int, w: int, fps: int, *, depth: bool,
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


def feature_stats(values: np.ndarray, *, image: bool, rgb: bool) -> dict[str, list]:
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
    for q in QUANTILES:
        out[f"q{round(q * 100):02d}"] = shape(np.quantile(v, q, axis=0))
    return out


def write_tasks(path: Path, tasks: Sequence[str]) -> None:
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
