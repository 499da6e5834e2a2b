"""Import a DP3 / iDP3 zarr replay buffer (zarr format 2 or 3) as demonstrations.

The layout is the one 3D Diffusion Policy writes (``gen_demonstration_*.py``,
``convert_real_robot_data.py``) and its ``ReplayBuffer.copy_from_path`` reads::

    <buffer>.zarr/
        data/point_cloud   float32 (T, P, 3 or 6)   xyz (+ rgb, 0-255 as DP3 renders it)
        data/state         float32 (T, S)           robot state (MetaWorld: 9-D agent_pos)
        data/action        float32 (T, A)
        data/depth         float32 (T, H, W)        optional
        data/img           uint8   (T, H, W, 3)     optional
        meta/episode_ends  int64   (E,)             exclusive end index of each episode

Read with the ``zarr`` package (format 2 and 3 stores alike). By default the recorded
clouds are used (cropped and farthest-point sampled by the same transforms as simulator
clouds); with ``--calibration`` and a ``data/depth`` array the clouds are made from the
depth instead (:class:`~lift3d_rl.data.recordings.CloudBuilder`). DP3's clouds are in the frame
its scripts chose (their MetaWorld clouds in a rotated camera frame, real-robot clouds in
the robot base frame after their crop): ``--frame`` records which one the buffer holds,
and training never mixes datasets of different frames silently (it is in the metadata).
Clouds must be in metres: a buffer whose points lie a median of more than 20 m from the
origin is refused, and ``--cloud-scale 0.001`` imports one recorded in millimetres.

What a buffer carries is kept: the rgb channels of a 6-channel ``data/point_cloud`` become
each point's colour (``point_rgb``, float32 in ``[0, 1]``; DP3 records 0-255, read as such
unless ``--color-scale 1`` says the buffer holds 0-1, ``--color-scale none`` drops
them) and follow their points through the crop and the sampling; with ``--store-pixels``
``data/img`` (uint8 ``(T, H, W, 3)``) is kept as ``pixels``. The dataset is named after
the buffer without its ``.zarr`` suffix (or ``--task``).

Command line (``lift3d-import-zarr``, or ``python -m lift3d_rl.data.recordings.dp3_zarr``)::

    lift3d-import-zarr data/metaworld_reach_expert.zarr \\
        --out data/real/dp3_reach --frame dp3_camera --num-points 512
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lift3d_rl import console
from lift3d_rl.cameras import CameraRig
from lift3d_rl.data.recordings.cli import positive_float, resolve_calibration, run_importer
from lift3d_rl.data.recordings.episodes import (
    ImportSettings,
    LazyFrames,
    RecordedEpisode,
    RecordingError,
)
from lift3d_rl.data.recordings.importer import import_episodes

__all__ = ["COLOR_SCALES", "import_zarr", "read_zarr_episodes"]

# How the rgb channels of a 6-channel data/point_cloud are scaled to [0, 1]: "auto" (0-255
# unless every value is within [0, 1]), "255" (DP3's renders: 0-255), "1" (already 0-1),
# "none" (drop them).
COLOR_SCALES = ("auto", "255", "1", "none")


def _zarr():
    try:
        import zarr
    except ImportError as err:
        raise ImportError("reading DP3 zarr buffers needs zarr: pip install "
                          "'lift3d_rl[real]' (or pip install zarr)") from err
    return zarr


def _open(path: Path):
    zarr = _zarr()
    if not path.exists():
        raise RecordingError(f"no zarr buffer at {path}; give the .zarr directory DP3 wrote")
    try:
        return zarr.open_group(str(path), mode="r")
    except Exception as err:  # noqa: BLE001  (zarr raises several types for bad stores)
        raise RecordingError(f"{path} is not a zarr group ({type(err).__name__}: {err}); "
                             "expected DP3's replay buffer (data/, meta/episode_ends)") from err


def _array(group, name: str, path: Path, *, required: bool):
    try:
        return group[name]
    except KeyError:
        if required:
            have = sorted(group["data"].keys()) if "data" in group else sorted(group.keys())
            raise RecordingError(f"{path} has no {name!r} (has data/{have}); a DP3 buffer "
                                 "holds data/action, data/state, data/point_cloud and "
                                 "meta/episode_ends") from None
        return None


MAX_CLOUD_M = 20.0  # recorded points farther than this (median) are not in metres


def _slices(arr, s: int, e: int, scale: float = 1.0) -> LazyFrames:
    """Steps ``s:e`` of a zarr array, read a block at a time (xyz scaled by ``scale``)."""
    def read(a: int, b: int) -> np.ndarray:
        out = np.asarray(arr[s + a:s + b], dtype=np.float32)
        if scale != 1.0:
            out[..., :3] *= np.float32(scale)
        return out

    return LazyFrames(e - s, read, frame_shape=tuple(arr.shape[1:]))


def _frames(arr, s: int, e: int) -> LazyFrames:
    """Steps ``s:e`` of a zarr array as stored (e.g. uint8 images), read a block at a time."""
    return LazyFrames(e - s, lambda a, b: np.asarray(arr[s + a:s + b]),
                      frame_shape=tuple(arr.shape[1:]))


def _colour_slices(cloud, s: int, e: int, scale: float, where: str) -> LazyFrames:
    """The rgb channels (3:6) of steps ``s:e`` of a 6-channel cloud as float32 ``[0, 1]``."""
    return LazyFrames(e - s, lambda a, b: _colours(np.asarray(cloud[s + a:s + b])[..., 3:6],
                                                   scale, f"{where}[{s + a}:{s + b}]"),
                      frame_shape=(int(cloud.shape[1]), 3))


def _check_cloud(cloud, path: Path, scale: float) -> None:
    """``data/point_cloud`` is ``(T, P, 3)`` xyz or ``(T, P, 6)`` xyz + rgb, as DP3 writes
    them, and its first frames' points are in metres."""
    if len(cloud.shape) != 3 or int(cloud.shape[-1]) not in (3, 6) or int(cloud.shape[1]) == 0:
        raise RecordingError(f"{path}/data/point_cloud has shape {tuple(cloud.shape)}; DP3 "
                             "clouds are (T, P, 3) xyz or (T, P, 6) xyz + rgb with P >= 1")
    head = np.asarray(cloud[: min(int(cloud.shape[0]), 8)], dtype=np.float64)[..., :3] * scale
    dist = np.linalg.norm(head.reshape(-1, 3), axis=1)
    dist = dist[np.isfinite(dist)]
    if dist.size and float(np.median(dist)) > MAX_CLOUD_M:
        med = float(np.median(dist))
        raise RecordingError(
            f"{path}: the points of data/point_cloud lie a median {med:.4g} m from the origin "
            f"(with --cloud-scale {scale:g}): not metres (millimetres?). Pass --cloud-scale "
            f"0.001 for millimetres (metres per recorded unit; cloud_scale= in Python)")


def read_zarr_episodes(path: str | os.PathLike, *, calibration: CameraRig | None = None,
                       state_key: str | None = "state",
                       cloud_scale: float = 1.0, pixels: bool = False,
                       color_scale: str = "auto") -> Iterator[RecordedEpisode]:
    """Yield the episodes of a DP3 zarr buffer (clouds and depth read a block at a time).

    Args:
        path: the ``.zarr`` directory.
        calibration: make clouds from ``data/depth`` with this (single) camera instead of
            using ``data/point_cloud``.
        state_key: the robot-state array under ``data/`` (None: no state).
        cloud_scale: metres per recorded point unit (0.001: clouds in millimetres).
        pixels: also read ``data/img`` (uint8 ``(T, H, W, 3)``) as the episodes' RGB.
        color_scale: how the rgb of 6-channel clouds maps to ``[0, 1]``
            (:data:`COLOR_SCALES`).

    Raises:
        RecordingError: a missing array, inconsistent lengths, ``episode_ends`` that are not
            1-D increasing ends, clouds that are not ``(T, P, 3+)`` or not in metres.
    """
    if color_scale not in COLOR_SCALES:
        raise RecordingError(f"unknown colour scale {color_scale!r}; expected one of "
                             f"{list(COLOR_SCALES)} (--color-scale)")
    path = Path(path)
    if not cloud_scale > 0 or not np.isfinite(cloud_scale):
        raise RecordingError(f"cloud_scale (--cloud-scale) must be a positive number of metres "
                             f"per recorded unit; got {cloud_scale}")
    g = _open(path)
    ends_arr = _array(g, "meta/episode_ends", path, required=True)
    if len(ends_arr.shape) != 1:
        raise RecordingError(f"{path}/meta/episode_ends has shape {tuple(ends_arr.shape)}; it "
                             "must be 1-D: the exclusive end step of each episode")
    ends = np.asarray(ends_arr[:], dtype=np.int64)
    action = _array(g, "data/action", path, required=True)
    if len(action.shape) != 2:
        raise RecordingError(f"{path}: data/action has shape {tuple(action.shape)}; expected "
                             "(T, A)")
    state = _array(g, f"data/{state_key}", path, required=True) if state_key else None
    depth, cloud = _observation_arrays(g, path, calibration, cloud_scale)
    img = _image_array(g, path) if pixels else None
    _check_steps(path, ends, int(action.shape[0]),
                 (("state", state), ("point_cloud", cloud), ("depth", depth), ("img", img)))
    with_colour = cloud is not None and int(cloud.shape[-1]) == 6 and color_scale != "none"
    scale = (_colour_scale(cloud, path) if with_colour and color_scale == "auto"
             else float(color_scale) if with_colour else 1.0)
    starts = np.concatenate([[0], ends[:-1]])
    camera = calibration.cameras[0].name if calibration is not None else "img"
    for i, (s, e) in enumerate(zip(starts.tolist(), ends.tolist(), strict=True)):
        src = f"{path} episode {i} (steps {s}:{e})"
        yield RecordedEpisode(
            index=i, source=src, action=np.asarray(action[s:e], dtype=np.float64),
            state=None if state is None else np.asarray(state[s:e], dtype=np.float32),
            depth={} if depth is None else {camera: _slices(depth, s, e)},
            rgb={} if img is None else {camera: _frames(img, s, e)},
            point_cloud=None if cloud is None else _slices(cloud, s, e, cloud_scale),
            point_rgb=(_colour_slices(cloud, s, e, scale, f"{path}/data/point_cloud")
                       if with_colour else None))


def _observation_arrays(g, path: Path, calibration: CameraRig | None,
                        cloud_scale: float) -> tuple[Any, Any]:
    """``(data/depth, None)`` with a calibration (one camera), else ``(None,
    data/point_cloud)``, each checked for its shape (and the cloud for its units)."""
    if calibration is not None:
        if len(calibration.cameras) != 1:
            raise RecordingError(f"{path}: data/depth is one camera; the calibration lists "
                                 f"{calibration.names}")
        depth = _array(g, "data/depth", path, required=True)
        if len(depth.shape) != 3:
            raise RecordingError(f"{path}: data/depth has shape {tuple(depth.shape)}; "
                                 "expected (T, H, W)")
        return depth, None
    cloud = _array(g, "data/point_cloud", path, required=True)
    _check_cloud(cloud, path, cloud_scale)
    return None, cloud


def _check_steps(path: Path, ends: np.ndarray, total: int,
                 arrays: Sequence[tuple[str, Any]]) -> None:
    """``episode_ends`` are increasing positive ends up to ``total`` (data/action's steps),
    and every other array present has ``total`` steps too."""
    if ends.size == 0 or (np.diff(ends) <= 0).any() or ends[0] <= 0:
        raise RecordingError(f"{path}/meta/episode_ends must be increasing positive ends; "
                             f"got {ends[:5].tolist()}...")
    for name, arr in arrays:
        if arr is not None and int(arr.shape[0]) != total:
            raise RecordingError(f"{path}: data/{name} has {arr.shape[0]} steps but data/action "
                                 f"has {total}; the buffer is inconsistent (re-export it)")
    if int(ends[-1]) != total:
        raise RecordingError(f"{path}: meta/episode_ends ends at {int(ends[-1])} but data/action "
                             f"has {total} steps; the buffer is inconsistent (re-export it)")


def _image_array(g, path: Path):
    """``data/img`` checked: uint8 ``(T, H, W, 3)``, channels last as DP3 stores it."""
    img = _array(g, "data/img", path, required=False)
    if img is None:
        raise RecordingError(f"--store-pixels: {path} has no data/img (has data/"
                             f"{sorted(g['data'].keys())}); drop --store-pixels")
    if img.ndim != 4 or int(img.shape[-1]) != 3 or np.dtype(img.dtype) != np.uint8:
        raise RecordingError(f"{path}/data/img is {img.dtype} {tuple(img.shape)}; --store-pixels "
                             "needs uint8 (T, H, W, 3) RGB, channels last (DP3 transposes "
                             "(T, 3, H, W) images before writing them)")
    return img


def _colour_scale(cloud, path: Path) -> float:
    """``auto``: 255 (DP3's renders) unless the first episode's colours are all in [0, 1]."""
    first = np.asarray(cloud[: min(int(cloud.shape[0]), 16)][..., 3:6])
    top = float(np.nanmax(first)) if first.size else 0.0
    return 1.0 if top <= 1.0 else 255.0


def _colours(rgb: np.ndarray, scale: float, where: str) -> np.ndarray:
    """Recorded rgb -> float32 ``[0, 1]``; values outside ``[0, scale]`` are an error."""
    out = np.asarray(rgb, dtype=np.float32) / np.float32(scale)
    if not np.isfinite(out).all() or ((out < 0) | (out > 1)).any():
        lo, hi = float(np.nanmin(rgb)), float(np.nanmax(rgb))
        raise RecordingError(
            f"{where}: point colours span [{lo:g}, {hi:g}], outside [0, {scale:g}]; channels "
            "3-5 must be rgb: give --color-scale 255 (0-255, DP3's renders) or 1 (0-1), or "
            "drop them with --color-scale none")
    return out


def zarr_format(path: str | os.PathLike) -> int:
    """2 or 3: the zarr format of the store at ``path``."""
    return int(_open(Path(path)).metadata.zarr_format)


def import_zarr(src: str | os.PathLike, dst: str | os.PathLike, settings: ImportSettings, *,
                calibration: str | os.PathLike | CameraRig | None = None,
                frame: str = "unknown", state_key: str | None = "state",
                cloud_scale: float = 1.0, color_scale: str = "auto", overwrite: bool = False,
                progress: bool = False) -> Path:
    """Import the DP3 zarr buffer at ``src`` as a demonstration dataset at ``dst``.

    Args:
        src: the ``.zarr`` directory.
        dst: the dataset to write (atomically).
        settings: points, crop box, actions, validation split.
        calibration: make clouds from ``data/depth`` with it (else the recorded clouds).
        frame: the frame the recorded clouds are in (recorded in the metadata).
        state_key: the state array under ``data/``.
        cloud_scale: metres per recorded point unit (0.001: clouds in millimetres; clouds
            whose points lie farther than 20 m are refused as not metres).
        color_scale: how the rgb of 6-channel clouds maps to ``[0, 1]``
            (:data:`COLOR_SCALES`; ``none`` drops it).
        overwrite: replace an existing ``dst`` (only a dataset written by lift3d_rl).

    ``settings.store_pixels`` keeps ``data/img`` as ``pixels`` (an error if there is none).
    """
    cal = resolve_calibration(calibration, src)
    src = Path(src)
    source = {"format": "dp3_zarr", "path": str(src.resolve()), "zarr_format": zarr_format(src),
              "frame": cal.frame if cal is not None else frame,
              "clouds": "depth" if cal is not None else "recorded", "cloud_scale": cloud_scale,
              "name": src.resolve().name.removesuffix(".zarr"), "color_scale": color_scale}
    episodes = read_zarr_episodes(src, calibration=cal, state_key=state_key,
                                  cloud_scale=cloud_scale, pixels=settings.store_pixels,
                                  color_scale=color_scale)
    return import_episodes(episodes, dst,
                           settings, calibration=cal, source=source, overwrite=overwrite,
                           progress=progress)


def main(argv: Sequence[str] | None = None) -> int:
    """``lift3d-import-zarr SRC --out DST [options]``: import, print the dataset's line."""
    p = console.command_parser("lift3d-import-zarr", "lift3d_rl.data.recordings.dp3_zarr",
                   "Import a DP3/iDP3 zarr replay buffer as demos.")
    p.add_argument("src", help="the .zarr directory")
    p.add_argument("--calibration", help="make clouds from data/depth with this calibration")
    p.add_argument("--frame", default="unknown",
                   help="frame of the recorded clouds (e.g. robot_base, dp3_camera)")
    p.add_argument("--state-key", default="state")
    p.add_argument("--no-state", action="store_true")
    p.add_argument("--cloud-scale", type=positive_float, default=1.0,
                   help="metres per recorded point unit (0.001: clouds in millimetres)")
    p.add_argument("--color-scale", default="auto", choices=COLOR_SCALES,
                   help="rgb of 6-channel clouds: 255 (DP3: 0-255), 1 (0-1), auto (255 unless "
                        "all <= 1), none (drop the colours)")
    return run_importer(p, argv, lambda a, settings: import_zarr(
        a.src, a.out, settings, calibration=a.calibration, frame=a.frame,
        state_key=None if a.no_state else a.state_key, cloud_scale=a.cloud_scale,
        color_scale=a.color_scale,
        overwrite=a.overwrite, progress=True))


if __name__ == "__main__":
    raise SystemExit(main())
