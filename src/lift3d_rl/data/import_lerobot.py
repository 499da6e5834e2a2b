"""Import a LeRobot dataset on disk (v2.1 / v3.0) with depth as demonstrations.

The frames are read by :class:`~lift3d_rl.data.frames_lerobot.LeRobotLayout`, the reader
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

Each camera of the calibration file (:mod:`lift3d_rl.data.calibration`) names its depth
feature (``key``) and optionally its RGB feature (``rgb_key``); without ``--calibration``
the dataset's own ``meta/calibration.yaml`` (or ``.json``) is used when it has one, else
per-camera features ``observation.intrinsics.<cam>`` (``[fx, fy, cx, cy]`` or a row-major
3x3 matrix, pixels) and ``observation.extrinsics.<cam>`` (a row-major 4x4 or 3x4
camera-to-world pose in OpenCV axes, metres) when the dataset records them
(:func:`feature_calibration`). LeRobot itself records neither: its RealSense driver stores
z16 depth as "mm" without the device's depth scale (an L515 counts 0.25 mm per unit), so
a calibration file with the true ``depth_scale`` is what fixes such recordings.

Command line::

    python -m lift3d_rl.data.import_lerobot /data/franka_pick --calibration cal.yaml \\
        --out data/real/franka_pick --action-rotation quat_xyzw \\
        --crop-low -0.3 -0.5 0.0 --crop-high 0.7 0.5 0.6 --num-points 1024
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import cast

import numpy as np

from lift3d_rl.data.calibration import Calibration, CalibrationError, CameraCalibration
from lift3d_rl.data.frames_lerobot import DEPTH_UNITS, LeRobotLayout, is_depth_feature
from lift3d_rl.data.real import (
    ImportSettings,
    RecordedEpisode,
    RecordingError,
    import_episodes,
    resolve_calibration,
    run_importer,
)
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


def feature_calibration(layout: LeRobotLayout) -> Calibration | None:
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
    return Calibration(tuple(cams), frame="world" if all(posed) else "camera",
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


def read_lerobot_episodes(root: str | os.PathLike, calibration: Calibration, *,
                          state_key: str | None = "observation.state",
                          action_key: str = "action", rgb: bool = False,
                          episodes: Sequence[int] | None = None) -> Iterator[RecordedEpisode]:
    """Yield the episodes of a LeRobot dataset as :class:`RecordedEpisode` (all frames).

    Args:
        root: the dataset directory (``meta/info.json``).
        calibration: its cameras (each ``key`` names a depth feature).
        state_key: the robot-state feature (None: no state).
        action_key: the action feature.
        rgb: also decode the cameras' ``rgb_key`` features.
        episodes: only these episode indices (default: all).

    Raises:
        DatasetError: not a LeRobot dataset; RecordingError: a missing feature.
    """
    layout = LeRobotLayout(Path(root))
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
    for name, k in ((state_key, "state"), (action_key, "action")):
        if name is not None and name not in layout.features:
            flag = "--state-key (or --no-state)" if k == "state" else "--action-key"
            raise RecordingError(f"{layout.root / 'meta/info.json'} has no {k} feature "
                                 f"{name!r}; features: {sorted(layout.features)}; set {flag}")
    tasks = layout.tasks()
    visual = {*depth_keys.values(), *rgb_keys.values()}
    columns = ["timestamp", "frame_index", "task_index", action_key]
    columns += [state_key] if state_key else []
    columns += [k for k in visual if layout.features[k].get("dtype") != "video"]
    wanted = None if episodes is None else {int(e) for e in episodes}
    for ep in layout.episodes():
        index = int(ep["episode_index"])
        if wanted is not None and index not in wanted:
            continue
        rows = layout.episode_rows(ep, columns)
        n = len(rows["frame_index"])
        idx = np.arange(n)
        source = f"{layout.root} episode {index}"
        try:
            depth = {cam: layout.decode(ep, k, rows, idx, depth=True)
                     for cam, k in depth_keys.items()}
            colour = {cam: layout.decode(ep, k, rows, idx, depth=False)
                      for cam, k in rgb_keys.items()}
        except DatasetError as err:  # a video shorter than the table, ...
            raise RecordingError(f"{source}: {err}") from None
        task_ids = rows["task_index"]
        yield RecordedEpisode(
            index=index, source=source,
            action=np.asarray(rows[action_key], dtype=np.float64).reshape(n, -1),
            state=(np.asarray(rows[state_key], dtype=np.float32).reshape(n, -1)
                   if state_key else None),
            depth=depth, rgb=colour, task=tasks.get(int(task_ids[0]), "") if n else "")


def import_lerobot(src: str | os.PathLike, dst: str | os.PathLike, settings: ImportSettings,
                   *, calibration: str | os.PathLike | Calibration | None = None,
                   state_key: str | None = "observation.state", action_key: str = "action",
                   overwrite: bool = False, progress: bool = False) -> Path:
    """Import the LeRobot dataset at ``src`` into a demonstration dataset at ``dst``.

    Args:
        src: the LeRobot dataset directory.
        dst: the dataset directory to write (atomically; see
            :func:`~lift3d_rl.data.real.import_episodes`).
        settings: points, crop box, actions, validation split.
        calibration: a calibration file (or object); default: ``src/meta/calibration.*``.
        state_key, action_key: the state and action features.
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
                "them to a YAML file (format: lift3d_rl.data.calibration) and pass "
                "--calibration FILE")
    cal = cast(Calibration, resolve_calibration(calibration, src))  # not None: see above
    episodes = read_lerobot_episodes(src, cal, state_key=state_key, action_key=action_key,
                                     rgb=settings.store_pixels)
    source = {"format": "lerobot", "path": str(Path(src).resolve()),
              "lerobot_version": layout.version, "fps": layout.fps,
              "depth_keys": {c.name: c.key for c in cal.cameras},
              "state_key": state_key, "action_key": action_key}
    return import_episodes(episodes, dst, settings, calibration=cal, source=source,
                           overwrite=overwrite, progress=progress)


def main(argv: Sequence[str] | None = None) -> Path:
    """``python -m lift3d_rl.data.import_lerobot SRC --out DST [options]``."""
    p = argparse.ArgumentParser(description="Import a LeRobot dataset with depth as demos.")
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
    main()


