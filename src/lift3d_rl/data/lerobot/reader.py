"""Read a LeRobot dataset on disk (no ``lerobot`` import): layout, tables, frames, depth.

The one LeRobot reader: the stage-1 frames converter (:mod:`lift3d_rl.data.frames.lerobot`)
and the recordings importer (:mod:`lift3d_rl.data.lerobot.recordings`) both read through it;
:mod:`lift3d_rl.data.lerobot.writer` writes what it (and LeRobot) reads.

The ``lerobot`` package pins other versions of torch, numpy and huggingface_hub than this
library (``pip install --dry-run lerobot`` downgrades torch to 2.10), so its on-disk
layout is read directly: ``meta/info.json`` (``codebase_version``, ``fps``,
``features``, ``data_path``, ``video_path``, ``chunks_size``), parquet tables (pyarrow)
and mp4 videos (the ffmpeg shipped with ``imageio-ffmpeg``, which decodes AV1, H.264 and
HEVC). Both layouts are supported:

* **v2.x**: one parquet file and one video per episode (``data/chunk-000/episode_000000.parquet``,
  ``videos/chunk-000/<key>/episode_000000.mp4``); ``meta/episodes.jsonl``,
  ``meta/tasks.jsonl``;
* **v3.0**: many episodes per file (``data/chunk-000/file-000.parquet``,
  ``videos/<key>/chunk-000/file-000.mp4``); ``meta/episodes/*/*.parquet`` gives each
  episode's rows and video time span, ``meta/tasks.parquet`` the task texts.

A feature can hold the RGB image or the depth map as a ``video``, an ``image`` (PNG/JPEG/TIFF
bytes in the parquet; 16-bit PNG, uint16 or float32 TIFF for depth) or a plain array
column. Depth is read in the units the recorder stored
(:func:`~lift3d_rl.data.lerobot.depth.depth_encoding`; LeRobot
records them as the feature's ``info.depth_unit``: ``"mm"`` for integer frames, ``"m"``
for float frames) and converted to metres with ``depth_scale`` (metres per stored unit:
``0.001`` for millimetres). A depth video holds either linear 16-bit units (``gray16le``,
e.g. FFV1) or LeRobot's 12-bit codes (``gray12le`` HEVC, the default of LeRobot >= 0.6),
which are dequantised with the parameters recorded beside them (``video.depth_min``,
``video.depth_max``, ``video.shift``, ``video.use_log``) exactly as LeRobot's reader does;
a video whose encoding cannot be told from info.json is refused, never guessed. Readings
of 0 stay 0 (no reading; LeRobot's code 0, which its reader returns as ``depth_min``, is
no reading too).
"""

from __future__ import annotations

import io
import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lift3d_rl.data.lerobot.depth import DepthEncoding, depth_encoding, is_depth_feature
from lift3d_rl.data.storage import DatasetError

__all__ = ["LeRobotLayout"]

log = logging.getLogger(__name__)


def _pyarrow():
    try:
        import pyarrow.parquet as pq
    except ImportError as err:
        raise ImportError("reading LeRobot datasets needs pyarrow: pip install "
                          "'lift3d_rl[frames]' (or pip install pyarrow)") from err
    return pq


class LeRobotLayout:
    """Read-only access to a LeRobot dataset directory (v2.x or v3.0).

    Args:
        root: the dataset directory (holds ``meta/info.json``).

    Raises:
        DatasetError: not a LeRobot dataset, or an unsupported version.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        info_path = self.root / "meta" / "info.json"
        if not info_path.is_file():
            raise DatasetError(f"{self.root} is not a LeRobot dataset (no meta/info.json)")
        try:
            self.info: dict[str, Any] = json.loads(info_path.read_text())
        except (OSError, ValueError) as err:
            raise DatasetError(f"{info_path} is unreadable ({type(err).__name__}: {err}); "
                               "re-download or re-convert the dataset") from err
        missing = [k for k in ("codebase_version", "fps", "features")
                   if not isinstance(self.info, dict) or k not in self.info]
        if missing:
            raise DatasetError(f"{info_path} lacks {missing} (not LeRobot's info.json layout); "
                               "re-download or re-convert the dataset")
        self.version = str(self.info.get("codebase_version", ""))
        if not self.version.startswith(("v2", "v3")):
            raise DatasetError(f"{self.root}: LeRobot codebase_version {self.version!r} is not "
                               "supported; expected v2.x or v3.0")
        self.v3 = self.version.startswith("v3")
        self.fps = float(self.info["fps"])
        features = self.info["features"]
        bad = ([] if not isinstance(features, dict) else
               sorted(k for k, v in features.items() if not isinstance(v, dict)))
        if not isinstance(features, dict) or bad:
            got = (f"a {type(features).__name__}" if not isinstance(features, dict) else
                   f"non-mapping entries for {bad[:5]}")
            raise DatasetError(
                f"{info_path}: 'features' must map each feature name to its description "
                f"({{\"observation.images.depth\": {{\"dtype\": \"video\", \"shape\": [...]}}, "
                f"...}}, LeRobot's layout); got {got}. Re-export the dataset with LeRobot")
        self.features: dict[str, Any] = features
        self.info_path = info_path

    def depth_encoding(self, key: str) -> DepthEncoding:
        """How feature ``key`` stores depth (:func:`depth_encoding`)."""
        return depth_encoding(self.features, key, self.info_path)

    # -- metadata ---------------------------------------------------------------------
    def tasks(self) -> dict[int, str]:
        """``task_index -> text``.

        Raises:
            DatasetError: the tasks file is missing or unreadable (the message names it).
        """
        meta = self.root / "meta"
        if not self.v3:
            path = meta / "tasks.jsonl"
            try:
                rows = _jsonl(path)
                return {int(r["task_index"]): str(r["task"]) for r in rows}
            except (KeyError, TypeError, ValueError) as err:
                raise DatasetError(f"{path}: every line must be a JSON object with task_index "
                                   f"and task ({type(err).__name__}: {err}); re-export the "
                                   "dataset's meta/") from None
        table = _read_parquet(meta / "tasks.parquet").to_pydict()
        text_col = "task" if "task" in table else "__index_level_0__"
        if text_col not in table:
            raise DatasetError(f"{meta / 'tasks.parquet'} has no task text column")
        return {int(i): str(t) for i, t in zip(table["task_index"], table[text_col], strict=True)}

    def episodes(self) -> list[dict[str, Any]]:
        """One dict per episode (``episode_index``, ``length`` and, for v3, file indices)."""
        meta = self.root / "meta"
        if not self.v3:
            entries = _jsonl(meta / "episodes.jsonl")
            bad = [r for r in entries if not isinstance(r, dict) or "episode_index" not in r]
            if bad:
                raise DatasetError(f"{meta / 'episodes.jsonl'}: a line without episode_index "
                                   f"({str(bad[0])[:80]}); re-export the dataset's meta/")
            return entries
        files = sorted((meta / "episodes").glob("*/*.parquet"))
        if not files:
            raise DatasetError(f"{meta / 'episodes'} holds no episode tables "
                               "(meta/episodes/chunk-*/file-*.parquet); re-export the dataset")
        rows: list[dict[str, Any]] = []
        for path in files:
            table = _read_parquet(path).to_pydict()
            names = list(table)
            rows += [{k: table[k][i] for k in names} for i in range(len(table[names[0]]))]
        return sorted(rows, key=lambda r: int(r["episode_index"]))

    def feature_key(self, wanted: str | None, kind: str) -> str:
        """The RGB (``kind="rgb"``) or depth feature: ``wanted``, else the only candidate."""
        if wanted is not None:
            if wanted not in self.features:
                raise DatasetError(f"no feature {wanted!r} in {self.root}; features: "
                                   f"{sorted(self.features)}")
            return wanted
        visual = [k for k, f in self.features.items() if f.get("dtype") in ("video", "image")]
        depthish = [k for k in visual if "depth" in k.lower()
                    or is_depth_feature(self.features[k])]
        candidates = depthish if kind == "depth" else [k for k in visual if k not in depthish]
        if kind == "depth" and not candidates:
            candidates = [k for k in self.features if "depth" in k.lower()]
        if len(candidates) != 1:
            flag = "frames.rgb_key" if kind == "rgb" else "frames.depth_key"
            raise DatasetError(f"cannot tell which feature of {self.root} is the {kind} image "
                               f"(candidates {candidates}); set {flag}=<feature name>")
        return candidates[0]

    # -- data -------------------------------------------------------------------------
    def data_file(self, episode: dict[str, Any]) -> Path:
        """The parquet file that holds ``episode``'s frames."""
        ep, chunks = int(episode["episode_index"]), int(self.info.get("chunks_size", 1000))
        if self.v3:
            path = self.info["data_path"].format(chunk_index=int(episode["data/chunk_index"]),
                                                 file_index=int(episode["data/file_index"]))
        else:
            path = self.info["data_path"].format(episode_chunk=ep // chunks, episode_index=ep)
        return self.root / path

    def episode_rows(self, episode: dict[str, Any], columns: Sequence[str]) -> dict[str, list]:
        """The parquet columns of one episode's frames, in frame order.

        Raises:
            DatasetError: the file is missing, unreadable or lacks a column (named).
        """
        ep = int(episode["episode_index"])
        table = _read_parquet(self.data_file(episode), list({*columns, "episode_index"}),
                              what=f"episode {ep}")
        data = table.to_pydict()
        keep = [i for i, e in enumerate(data["episode_index"]) if int(e) == ep]
        order = sorted(keep, key=lambda i: int(data["frame_index"][i]))
        return {c: [data[c][i] for i in order] for c in columns}

    def video_frames(self, episode: dict[str, Any], key: str, timestamps: Sequence[float],
                     *, depth: bool = False, first_frame: int = 0) -> np.ndarray:
        """Decode the frames of ``key`` at ``timestamps`` (seconds in the episode).

        ffmpeg seeks to the episode's frame ``first_frame`` (every timestamp must be at or
        after it), so a block of a long episode decodes only its own frames. The seek aims
        half a frame early: a frame stamped exactly at the seek time may be stamped a hair
        before it in the file's time base, and ffmpeg's accurate seek would drop it.

        Returns:
            ``(K, H, W, 3)`` uint8 (RGB), or ``(K, H, W)`` depth samples as stored
            (uint16 at the video's own bit depth: linear units or LeRobot's codes).
        """
        import imageio_ffmpeg

        ep, chunks = int(episode["episode_index"]), int(self.info.get("chunks_size", 1000))
        start = 0.0
        if self.v3:
            path = self.info["video_path"].format(
                video_key=key, chunk_index=int(episode[f"videos/{key}/chunk_index"]),
                file_index=int(episode[f"videos/{key}/file_index"]))
            start = float(episode[f"videos/{key}/from_timestamp"])
        else:
            path = self.info["video_path"].format(episode_chunk=ep // chunks, video_key=key,
                                                  episode_index=ep)
        bits = self.depth_encoding(key).bits if depth else 8
        sixteen = bits > 8
        # depth is read at its native bit depth (gray12le: 12-bit samples in 16-bit words,
        # not rescaled to 16 bits), so LeRobot's codes come back exactly
        pix_fmt = self.depth_encoding(key).pix_fmt if depth else "rgb24"
        seek = start + (first_frame - 0.5) / self.fps
        wanted = {int(round(t * self.fps)) - first_frame: i for i, t in enumerate(timestamps)}
        if min(wanted) < 0:
            raise ValueError(f"timestamps before frame {first_frame}: {min(timestamps)}")
        last = max(wanted)
        # bits_per_pixel sizes each raw frame read from ffmpeg's pipe (24 by default)
        reader = imageio_ffmpeg.read_frames(str(self.root / path), pix_fmt=pix_fmt,
                                            input_params=["-ss", f"{max(seek, 0.0):.6f}"],
                                            bits_per_pixel=16 if sixteen else 8 if depth else 24)
        meta = next(reader)
        w, h = meta["size"]
        dtype = np.uint16 if sixteen else np.uint8
        shape = (h, w) if depth else (h, w, 3)
        out: list[np.ndarray | None] = [None] * len(timestamps)
        try:
            for n, buf in enumerate(reader):
                if n in wanted:
                    out[wanted[n]] = np.frombuffer(buf, dtype=dtype).reshape(shape).copy()
                if n >= last:
                    break
        finally:
            reader.close()
        frames = [o for o in out if o is not None]
        if len(frames) < len(out):
            raise DatasetError(f"{path}: the video ends before timestamp {max(timestamps):.3f}s")
        return np.stack(frames)

    def decode(self, episode: dict[str, Any], key: str, rows: dict[str, list],
               idx: np.ndarray, *, depth: bool, first_frame: int = 0) -> np.ndarray:
        """Frames ``idx`` of ``key`` as ``(K, H, W, 3)`` RGB or ``(K, H, W)`` depth values.

        Depth comes in the units it was stored in (LeRobot's ``depth_unit``; a video's
        12-bit codes dequantised to that unit, see :meth:`DepthEncoding.to_stored`).
        """
        dtype = self.features[key].get("dtype")
        if dtype == "video":
            frames = self.video_frames(episode, key, [rows["timestamp"][i] for i in idx],
                                       depth=depth, first_frame=first_frame)
            return self.depth_encoding(key).to_stored(frames) if depth else frames
        values = [rows[key][i] for i in idx]
        if dtype == "image":
            from PIL import Image

            def load(v: Any) -> np.ndarray:
                blob = v["bytes"] if isinstance(v, dict) and v.get("bytes") else None
                img = Image.open(io.BytesIO(blob)) if blob else Image.open(self.root / v["path"])
                arr = np.asarray(img if depth else img.convert("RGB"))
                return arr[..., 0] if depth and arr.ndim == 3 else arr

            return np.stack([load(v) for v in values])
        arr = np.asarray(values, dtype=np.float32 if depth else np.uint8)
        if depth and arr.ndim == 4 and arr.shape[-1] == 1:
            arr = arr[..., 0]
        if not depth and arr.ndim == 4 and arr.shape[1] == 3:  # (K, 3, H, W)
            arr = arr.transpose(0, 2, 3, 1)
        return arr


def _jsonl(path: Path) -> list[Any]:
    """The JSON values of a ``.jsonl`` file (errors name the file and the line)."""
    try:
        lines = path.read_text().splitlines()
    except OSError as err:
        raise DatasetError(f"{path} cannot be read ({type(err).__name__}: {err}); a LeRobot "
                           "v2 dataset needs it: re-download or re-export the dataset") from None
    out = []
    for n, line in enumerate(lines, 1):
        if line.strip():
            try:
                out.append(json.loads(line))
            except ValueError as err:
                raise DatasetError(f"{path} line {n} is not JSON ({err}); re-export the "
                                   "dataset's meta/") from None
    return out


def _read_parquet(path: Path, columns: Sequence[str] | None = None, *, what: str = ""):
    """A parquet table (pyarrow); a missing, truncated or column-less file -> DatasetError."""
    pq = _pyarrow()
    for_what = f" ({what})" if what else ""
    try:
        names = pq.read_schema(path).names
        missing = sorted(set(columns or ()) - set(names))
        if missing:
            raise DatasetError(f"{path}{for_what} has no column {missing} (columns: {names}); "
                               "the feature is in meta/info.json but not in the data: "
                               "re-export the dataset, or pick another feature")
        return pq.read_table(path, columns=list(columns) if columns is not None else None)
    except FileNotFoundError:
        raise DatasetError(f"{path}{for_what} is missing; re-download or re-export the "
                           "dataset") from None
    except DatasetError:
        raise
    except Exception as err:  # noqa: BLE001  (pyarrow raises ArrowInvalid, OSError, ...)
        raise DatasetError(f"{path}{for_what} cannot be read as parquet ({type(err).__name__}: "
                           f"{err}): truncated or corrupt? re-download or re-export it") from None
