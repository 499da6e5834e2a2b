"""Import a LeRobot dataset on disk (v2.1 / v3.0) with depth as demonstrations.

The frames are read by :class:`~lift3d_rl.data.lerobot.reader.LeRobotLayout`, the reader
the stage-1 frame importer uses (parquet through pyarrow, videos through the ffmpeg of
``imageio-ffmpeg``): depth as 16-bit PNG or TIFF images in the parquet (or next to it),
as a plain array column, or as a depth video (LeRobot's 12-bit codes, dequantised with the
parameters info.json records, or 16-bit ``gray16le`` units); optional RGB; ``observation.state``
and ``action``; the task text of every episode.

TorchRL's own reader (``torchrl.data.datasets.LeRobotExperienceReplay``, torchrl 0.15)
is not used for this: it locates a dataset with ``huggingface_hub.snapshot_download``
(a hub repo id, not a local directory a robot just wrote), it decodes video columns with
``torchcodec`` into ``uint8`` frames (16-bit depth would lose its precision; torchcodec is
not installed here either), and it needs the ``datasets`` package. Its column mapping
(``observation.state`` -> state, ``action``, ``episode_index`` -> episode) is what this
importer follows.

Each camera of the calibration file (:mod:`lift3d_rl.cameras.rig`) names its depth
feature (``key``) and optionally its RGB feature (``rgb_key``); without ``--calibration``
the dataset's own ``meta/calibration.yaml`` (or ``.json``) is used when it has one, else
per-camera features ``observation.intrinsics.<cam>`` (``[fx, fy, cx, cy]`` or a row-major
3x3 matrix, pixels) and ``observation.extrinsics.<cam>`` (a row-major 4x4 or 3x4
camera-to-world pose in OpenCV axes, metres) when the dataset records them
(:func:`feature_calibration`). LeRobot itself records neither: its RealSense driver stores
z16 depth as "mm" without the device's depth scale (an L515 counts 0.25 mm per unit), so
a calibration file with the true ``depth_scale`` is what fixes such recordings.

Command line (``lift3d-import-lerobot``, or ``python -m lift3d_rl.data.lerobot.recordings``)::

    lift3d-import-lerobot /data/franka_pick --calibration cal.yaml \\
        --out data/real/franka_pick --action-rotation quat_xyzw \\
        --crop-low -0.3 -0.5 0.0 --crop-high 0.7 0.5 0.6 --num-points 1024
"""

from __future__ import annotations

import collections
import dataclasses
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from lift3d_rl import console
from lift3d_rl.cameras import CalibrationError, CameraCalibration, CameraRig
from lift3d_rl.data.lerobot.depth import DEPTH_UNITS, is_depth_feature
from lift3d_rl.data.lerobot.reader import LeRobotLayout
from lift3d_rl.data.recordings.cli import resolve_calibration, run_importer
from lift3d_rl.data.recordings.episodes import (
    ImportSettings,
    LazyFrames,
    RecordedEpisode,
    RecordingError,
)
from lift3d_rl.data.recordings.importer import import_episodes
from lift3d_rl.data.storage import DatasetError

__all__ = ["dataset_calibration", "feature_calibration", "import_lerobot",
           "read_lerobot_episodes"]

CALIBRATION_NAMES = ("calibration.yaml", "calibration.yml", "calibration.json")
INTRINSICS_PREFIX, EXTRINSICS_PREFIX = "observation.intrinsics.", "observation.extrinsics."


def dataset_calibration(root: str | os.PathLike) -> Path | None:
    """The calibration file a LeRobot dataset ships in ``meta/``, if any."""
    for name in CALIBRATION_NAMES:
        path = Path(root) / "meta" / name
        if path.is_file():
            return path
    return None


def _constant_feature(layout: LeRobotLayout, key: str, sizes: tuple[int, ...]) -> np.ndarray:
    """The value of a per-frame feature that must not change (a static calibration)."""
    first = layout.episodes()[0]
    values = np.asarray(layout.episode_rows(first, ["frame_index", key])[key], np.float64)
    values = values.reshape(len(values), -1)
    where = f"{layout.info_path}: feature {key!r}"
    if values.shape[1] not in sizes or not np.isfinite(values).all():
        raise CalibrationError(f"{where} holds {values.shape[1]} values per frame (or non-finite "
                               f"ones); expected one of {list(sizes)}. Pass --calibration FILE")
    if not np.allclose(values, values[0], rtol=0, atol=1e-9):
        raise CalibrationError(f"{where} changes between frames; a moving camera is not "
                               "supported: pass --calibration FILE with its fixed pose")
    return values[0]


def feature_calibration(layout: LeRobotLayout) -> CameraRig | None:
    """Cameras from ``observation.intrinsics.<cam>`` / ``observation.extrinsics.<cam>``.

    ``<cam>``'s depth is ``observation.images.<cam>_depth`` (or ``observation.images.<cam>``
    when that is a depth map), its RGB ``observation.images.<cam>`` when that is colour.
    The depth scale follows the feature's ``depth_unit`` (metres: 1, else 0.001). Without
    extrinsics for every camera, clouds stay in the (single) camera's frame.

    Returns:
        None when the dataset has no intrinsics features.
    """
    feats = layout.features
    names = sorted(k[len(INTRINSICS_PREFIX):] for k in feats if k.startswith(INTRINSICS_PREFIX))
    if not names:
        return None
    cams, posed = [], []
    for name in names:
        image = f"observation.images.{name}"
        depth_key = next((k for k in (f"{image}_depth", image)
                          if k in feats and is_depth_feature(feats[k])), None)
        if depth_key is None:
            raise CalibrationError(
                f"{layout.info_path}: {INTRINSICS_PREFIX}{name} has no depth feature "
                f"{image}_depth (with info.is_depth_map true); pass --calibration FILE")
        k = _constant_feature(layout, INTRINSICS_PREFIX + name, (4, 9))
        fx, fy, cx, cy = (k if k.size == 4 else k[[0, 4, 2, 5]]).tolist()
        pose = None
        if EXTRINSICS_PREFIX + name in feats:
            pose = _constant_feature(layout, EXTRINSICS_PREFIX + name, (12, 16)).reshape(-1, 4)
        posed.append(pose is not None)
        unit = (feats[depth_key].get("info") or {}).get("depth_unit") or "mm"
        h, w = (int(v) for v in feats[depth_key]["shape"][:2])
        rgb = image if image in feats and not is_depth_feature(feats[image]) else None
        cams.append(CameraCalibration(
            name=name, height=h, width=w, fx=fx, fy=fy, cx=cx, cy=cy,
            camera_to_world=pose if pose is not None else np.eye(4), convention="opencv",
            depth_scale=DEPTH_UNITS.get(unit, 0.001), key=depth_key, rgb_key=rgb))
    if any(posed) and not all(posed):
        raise CalibrationError(f"{layout.info_path}: {EXTRINSICS_PREFIX}<cam> exists for some "
                               "cameras only; record it for every camera or pass --calibration")
    return CameraRig(tuple(cams), frame="world" if all(posed) else "camera",
                     source=f"{layout.info_path} (observation.intrinsics/extrinsics features)")


def _check_depth_unit(layout: LeRobotLayout, cam: CameraCalibration, cal_file: str) -> None:
    """The calibration's depth_scale must fit the unit LeRobot recorded (``depth_unit``)."""
    unit = layout.depth_encoding(str(cam.key)).unit
    if unit == "m" and cam.depth_scale != 1.0:
        raise CalibrationError(
            f"{layout.info_path}: {cam.key} records depth_unit 'm' (metres, float frames) but "
            f"camera {cam.name!r} of {cal_file} has depth_scale {cam.depth_scale}: set "
            "depth_scale: 1.0 for it")
    if unit == "mm" and cam.depth_scale >= 0.01:
        raise CalibrationError(
            f"{layout.info_path}: {cam.key} records depth_unit 'mm' but camera {cam.name!r} of "
            f"{cal_file} has depth_scale {cam.depth_scale} (metres per unit): set 0.001, or the "
            "device's own depth scale (RealSense L515: 0.00025)")


def _feature(layout: LeRobotLayout, key: str | None, what: str, cal_file: str) -> str:
    if key is None:
        raise CalibrationError(f"{cal_file}: camera {what} has no `key`; set it to the "
                               f"dataset's depth feature (features: {sorted(layout.features)})")
    if key not in layout.features:
        raise RecordingError(
            f"{layout.root / 'meta/info.json'} has no feature {key!r} (camera {what} of "
            f"{cal_file}); features: {sorted(layout.features)}. Fix the camera's key/rgb_key")
    return key


class _TableFrames:
    """One in-table visual column (images or arrays) of one episode, read a block at a time.

    The parquet file is streamed in small record batches (in file order, which is frame
    order in the files LeRobot writes), so memory holds about one row group, not the
    episode. Rows out of frame order fall back to reading the column whole.
    """

    BATCH_ROWS = 32

    def __init__(self, layout: LeRobotLayout, episode: dict, key: str,
                 frame_index: Sequence[int]) -> None:
        self.layout, self.episode, self.key = layout, episode, key
        self.ep = int(episode["episode_index"])
        self.path = layout.data_file(episode)
        self.expected = [int(f) for f in frame_index]
        self._it: Iterator[Any] | None = None
        self._pending: collections.deque[tuple[int, Any]] = collections.deque()
        self._pos = 0
        self._all: list[Any] | None = None

    def _restart(self) -> None:
        import pyarrow.parquet as pq

        table = pq.ParquetFile(self.path)
        if self.key not in table.schema_arrow.names:
            raise DatasetError(f"{self.path} (episode {self.ep}) has no column [{self.key!r}] "
                               f"(columns: {table.schema_arrow.names}); the feature is in "
                               "meta/info.json but not in the data: re-export the dataset, or "
                               "set the camera's key to another feature")
        self._it = table.iter_batches(
            batch_size=self.BATCH_ROWS, columns=[self.key, "episode_index", "frame_index"])
        self._pending.clear()
        self._pos = 0

    def values(self, start: int, stop: int) -> list[Any]:
        """The column's values of frames ``start:stop`` (frame order)."""
        if self._all is not None:
            return self._all[start:stop]
        if self._it is None or start < self._pos:
            self._restart()
        assert self._it is not None
        out: list[Any] = []
        while self._pos < stop:
            if not self._pending:
                batch = next(self._it, None)
                if batch is None:
                    break
                d = batch.to_pydict()
                self._pending.extend((int(f), v) for e, f, v in zip(
                    d["episode_index"], d["frame_index"], d[self.key], strict=True)
                    if int(e) == self.ep)
                continue
            frame, value = self._pending.popleft()
            if frame != self.expected[self._pos]:  # not in frame order: read it whole
                self._all = self.layout.episode_rows(self.episode, [self.key])[self.key]
                return self._all[start:stop]
            if self._pos >= start:
                out.append(value)
            self._pos += 1
        return out


def _video_block(layout: LeRobotLayout, episode: dict, key: str, timestamps: Sequence[float],
                 start: int, stop: int, *, depth: bool) -> np.ndarray:
    """Frames ``start:stop`` of a video feature: ffmpeg seeks to the block's first frame
    (:meth:`~lift3d_rl.data.lerobot.reader.LeRobotLayout.video_frames`), so each block
    decodes only its own frames, in v2.x (a video per episode) and v3.0 (episodes at
    ``videos/<key>/from_timestamp`` of a shared file) alike."""
    return layout.decode(episode, key, {"timestamp": list(timestamps[start:stop])},
                         np.arange(stop - start), depth=depth, first_frame=start)


def _frames(layout: LeRobotLayout, episode: dict, key: str, rows: dict[str, list], *,
            depth: bool, source: str) -> LazyFrames:
    """Feature ``key`` of one episode as :class:`LazyFrames` (decoded a block at a time).

    Decoding errors (a missing video, a garbage or wrongly sized image) name the episode,
    the frames, the feature and its file.
    """
    n = len(rows["frame_index"])
    video = layout.features[key].get("dtype") == "video"
    table = None if video else _TableFrames(layout, episode, key, rows["frame_index"])
    first: list[tuple[int, ...]] = []
    where = f"the episode's video of {key!r}" if video else str(layout.data_file(episode))

    def read(start: int, stop: int) -> np.ndarray:
        if stop <= start:
            return np.zeros((0, 0, 0))
        try:
            if table is None:
                out = _video_block(layout, episode, key, rows["timestamp"], start, stop,
                                   depth=depth)
            else:
                values = table.values(start, stop)
                if len(values) < stop - start:
                    raise DatasetError(f"{where} holds {start + len(values)} rows of the "
                                       f"episode, not {n}")
                out = layout.decode(episode, key, {key: values}, np.arange(len(values)),
                                    depth=depth)
        except DatasetError as err:
            raise RecordingError(f"{source}: feature {key!r}: {err}") from None
        except (OSError, ValueError, RuntimeError, SyntaxError, KeyError, TypeError) as err:
            raise RecordingError(
                f"{source}: frames {start}..{stop - 1} of feature {key!r} ({where}) cannot be "
                f"decoded ({type(err).__name__}: {err}): a garbage, missing or differently "
                "sized image? Re-export the episode, or drop it") from None
        shape = tuple(out.shape[1:])
        first.append(shape) if not first else None
        if shape != first[0]:
            raise RecordingError(f"{source}: frames {start}..{stop - 1} of feature {key!r} "
                                 f"({where}) are {shape}, earlier frames {first[0]}: every "
                                 "frame of a camera must have one size; re-export the episode")
        return out

    return LazyFrames(n, read)


def read_lerobot_episodes(root: str | os.PathLike, calibration: CameraRig, *,
                          state_key: str | None = "observation.state",
                          action_key: str = "action", rgb: bool = False,
                          episodes: Sequence[int] | None = None) -> Iterator[RecordedEpisode]:
    """Yield the episodes of a LeRobot dataset as :class:`RecordedEpisode`.

    Depth and colour are :class:`~lift3d_rl.data.recordings.episodes.LazyFrames`: decoded when a
    block of frames is asked for, so an episode is never held in memory whole.

    Args:
        root: the dataset directory (``meta/info.json``).
        calibration: its cameras (each ``key`` names a depth feature).
        state_key: the robot-state feature (None: no state).
        action_key: the action feature.
        rgb: also decode the cameras' ``rgb_key`` features.
        episodes: only these episode indices (default: all).

    Raises:
        DatasetError: not a LeRobot dataset, or a missing/unreadable file; RecordingError:
            a missing feature, an empty episode, metadata and data that disagree (length,
            task index).
    """
    layout = LeRobotLayout(Path(root))
    depth_keys, rgb_keys = _camera_features(layout, calibration, rgb=rgb)
    for name, k in ((state_key, "state"), (action_key, "action")):
        if name is not None and name not in layout.features:
            flag = "--state-key (or --no-state)" if k == "state" else "--action-key"
            raise RecordingError(f"{layout.root / 'meta/info.json'} has no {k} feature "
                                 f"{name!r}; features: {sorted(layout.features)}; set {flag}")
    tasks = layout.tasks()
    columns = ["timestamp", "frame_index", "task_index", action_key]
    columns += [state_key] if state_key else []
    wanted = None if episodes is None else {int(e) for e in episodes}
    for ep in layout.episodes():
        index = int(ep["episode_index"])
        if wanted is not None and index not in wanted:
            continue
        rows = layout.episode_rows(ep, columns)
        n = len(rows["frame_index"])
        source = f"{layout.root} episode {index}"
        _check_episode(layout, ep, rows, tasks, source)
        depth = {cam: _frames(layout, ep, k, rows, depth=True, source=source)
                 for cam, k in depth_keys.items()}
        colour = {cam: _frames(layout, ep, k, rows, depth=False, source=source)
                  for cam, k in rgb_keys.items()}
        yield RecordedEpisode(
            index=index, source=source,
            action=np.asarray(rows[action_key], dtype=np.float64).reshape(n, -1),
            state=(np.asarray(rows[state_key], dtype=np.float32).reshape(n, -1)
                   if state_key else None),
            depth=dict(depth), rgb=dict(colour), task=tasks[int(rows["task_index"][0])])


def _camera_features(layout: LeRobotLayout, calibration: CameraRig, *,
                     rgb: bool) -> tuple[dict[str, str], dict[str, str]]:
    """``({camera: depth feature}, {camera: RGB feature})`` (RGB only with ``rgb``), each
    checked to exist; one camera without a ``key`` takes the dataset's only depth feature."""
    cal_file = calibration.source
    if len(calibration.cameras) == 1 and calibration.cameras[0].key is None:
        try:  # one camera without a key: the dataset's only depth feature
            only = layout.feature_key(None, "depth")
        except DatasetError:
            only = None
        calibration = dataclasses.replace(calibration, cameras=(
            dataclasses.replace(calibration.cameras[0], key=only),))
    depth_keys = {c.name: _feature(layout, c.key, repr(c.name), cal_file)
                  for c in calibration.cameras}
    for c in calibration.cameras:
        _check_depth_unit(layout, c, cal_file)
    rgb_keys = ({c.name: _feature(layout, c.rgb_key, repr(c.name), cal_file)
                 for c in calibration.cameras if c.rgb_key} if rgb else {})
    return depth_keys, rgb_keys


def _check_episode(layout: LeRobotLayout, ep: dict[str, Any], rows: dict[str, list],
                   tasks: dict[int, str], source: str) -> None:
    """Refuse an episode that is empty, whose metadata gives another length than its
    data file holds, or whose task index is not in the tasks table."""
    index, n = int(ep["episode_index"]), len(rows["frame_index"])
    tasks_file = "meta/tasks.parquet" if layout.v3 else "meta/tasks.jsonl"
    episodes_file = "meta/episodes/" if layout.v3 else "meta/episodes.jsonl"
    data_file = layout.data_file(ep).relative_to(layout.root)
    if n == 0:
        raise RecordingError(f"{source}: {data_file} holds no frame of episode {index} "
                             f"(an empty episode); re-export it, or drop it from "
                             f"{episodes_file}")
    if ep.get("length") is not None and int(ep["length"]) != n:
        raise RecordingError(
            f"{source}: {episodes_file} says {int(ep['length'])} frames but {data_file} "
            f"holds {n}: a truncated or re-written episode; re-export it, or drop it")
    task_ids = sorted({int(t) for t in rows["task_index"]} - set(tasks))
    if task_ids:
        raise RecordingError(f"{source}: task_index {task_ids} of {data_file} is not in "
                             f"{tasks_file} (task indices {sorted(tasks)[:10]}); add the "
                             "task or fix the episode's task_index")


def import_lerobot(src: str | os.PathLike, dst: str | os.PathLike, settings: ImportSettings,
                   *, calibration: str | os.PathLike | CameraRig | None = None,
                   state_key: str | None = "observation.state", action_key: str = "action",
                   overwrite: bool = False, progress: bool = False) -> Path:
    """Import the LeRobot dataset at ``src`` into a demonstration dataset at ``dst``.

    Args:
        src: the LeRobot dataset directory.
        dst: the dataset directory to write (atomically; see
            :func:`~lift3d_rl.data.recordings.import_episodes`).
        settings: points, crop box, actions, validation split.
        calibration: a calibration file (or object); default: ``src/meta/calibration.*``.
        state_key: the state feature.
        action_key: the action feature.
        overwrite: replace an existing ``dst``.

    Returns:
        ``dst``.
    """
    layout = LeRobotLayout(Path(src))
    if calibration is None:
        calibration = dataset_calibration(src) or feature_calibration(layout)
        if calibration is None:
            raise CalibrationError(
                f"{src} has no meta/calibration.yaml, no observation.intrinsics.<cam> features "
                "and no --calibration was given (LeRobot records no camera calibration). Real "
                "depth needs each camera's intrinsics, camera_to_world and depth_scale: write "
                "them to a YAML file (format: lift3d_rl.cameras.rig) and pass "
                "--calibration FILE")
    cal = cast(CameraRig, resolve_calibration(calibration, src))  # not None: see above
    episodes = read_lerobot_episodes(src, cal, state_key=state_key, action_key=action_key,
                                     rgb=settings.store_pixels)
    source = {"format": "lerobot", "path": str(Path(src).resolve()),
              "lerobot_version": layout.version, "fps": layout.fps,
              "depth_keys": {c.name: c.key for c in cal.cameras},
              "state_key": state_key, "action_key": action_key}
    return import_episodes(episodes, dst, settings, calibration=cal, source=source,
                           overwrite=overwrite, progress=progress)


def main(argv: Sequence[str] | None = None) -> int:
    """``lift3d-import-lerobot SRC --out DST [options]``: import, print the dataset's line."""
    p = console.command_parser("lift3d-import-lerobot", "lift3d_rl.data.lerobot.recordings",
                   "Import a LeRobot dataset with depth as demos.")
    p.add_argument("src", help="LeRobot dataset directory (holds meta/info.json)")
    p.add_argument("--calibration", help="calibration YAML/JSON (default: SRC/meta/calibration.*)")
    p.add_argument("--state-key", default="observation.state")
    p.add_argument("--no-state", action="store_true", help="the dataset has no robot state")
    p.add_argument("--action-key", default="action")
    return run_importer(p, argv, lambda a, settings: import_lerobot(
        a.src, a.out, settings, calibration=a.calibration,
        state_key=None if a.no_state else a.state_key, action_key=a.action_key,
        overwrite=a.overwrite, progress=True))


if __name__ == "__main__":
    raise SystemExit(main())


