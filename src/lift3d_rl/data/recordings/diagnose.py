"""Why a recorded frame gave no point: the importers' error for an empty cloud.

The sampler's own error ("no valid point left in the cloud") cannot know the recording, the
frame or the importer's options. :func:`no_point_error` is raised instead, before sampling:
it names the episode, the frame and each camera, and checks the usual causes in turn: depth
all 0/NaN, depth that looks 8-bit, every reading outside ``depth_range``, a principal point
outside the image, a camera pose in millimetres, and last a crop box that misses the cloud
(with the cloud's extent, so the box can be set). :func:`no_recorded_point_error` does the
same for clouds recorded as points (DP3).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from lift3d_rl.cameras import CameraRig
from lift3d_rl.data.recordings.clouds import CloudBuilder
from lift3d_rl.data.recordings.episodes import RecordingError

__all__ = ["no_point_error", "no_recorded_point_error"]

CROP_OPTION = "crop_low/crop_high (--crop-low/--crop-high)"
MAX_POSE_M = 20.0  # a camera farther than this from the origin: its pose is not in metres


def _extent(points: np.ndarray) -> str:
    pts = points[np.isfinite(points).all(-1)]
    if pts.size == 0:
        return "no finite point"
    lo, hi = pts.min(0), pts.max(0)
    return ", ".join(f"{a} [{lo[i]:.3g}, {hi[i]:.3g}]" for i, a in enumerate("xyz"))


def _crop(crop_low: Sequence[float] | None, crop_high: Sequence[float] | None) -> str:
    return (f"{list(crop_low)} .. {list(crop_high)}" if crop_low is not None
            and crop_high is not None else "none")


def _camera_cause(raw: np.ndarray, cal: CameraRig, i: int) -> str | None:
    """The likely reason camera ``i`` sees nothing in this frame, if one is evident."""
    cam = cal.cameras[i]
    vals = np.asarray(raw)
    finite = vals[np.isfinite(vals)] if vals.dtype.kind == "f" else vals
    if finite.size == 0 or not (finite > 0).any():
        return (f"camera {cam.name!r}: its depth is all 0/NaN in this frame (a dropped frame, or "
                f"`key` {cam.key!r} is not the depth stream)")
    if vals.dtype == np.uint8 or (float(finite.max()) <= 255 and cam.depth_scale < 0.01
                                  and np.allclose(finite, np.round(finite))):
        return (f"camera {cam.name!r}: depth looks 8-bit (max {float(finite.max()):.0f}): a "
                "colour or 8-bit stream, not 16-bit depth; check the camera's `key` and "
                "that the depth was recorded with 16 bits")
    metres = cam.to_metres(vals)
    if not (metres > 0).any():
        med = float(np.median(finite[finite > 0])) * cam.depth_scale
        return (f"camera {cam.name!r}: every reading (median {med:.4g} m) is outside its "
                f"depth_range {list(cam.depth_range)} m; check depth_scale and depth_range")
    if not (0 <= cam.cx <= cam.width and 0 <= cam.cy <= cam.height):
        return (f"camera {cam.name!r}: its principal point (cx {cam.cx:g}, cy {cam.cy:g}) lies "
                f"outside its {cam.width}x{cam.height} image: intrinsics of another image size?")
    t = float(np.linalg.norm(cam.camera_to_world[:3, 3]))
    if t > MAX_POSE_M:
        return (f"camera {cam.name!r}: camera_to_world puts it {t:.4g} from the origin: a "
                "translation in millimetres? camera_to_world is in metres")
    return None


def no_point_error(where: str, frame: int, calibration: CameraRig,
                   raw: Sequence[np.ndarray], crop_low: Sequence[float] | None,
                   crop_high: Sequence[float] | None) -> RecordingError:
    """The error for a frame whose cameras gave no point inside the crop box.

    Args:
        where: the episode and its file(s).
        frame: the frame's index in the episode.
        calibration: the cameras.
        raw: each camera's stored depth ``(H, W)`` of that frame (calibration order).
        crop_low: the crop box's low corner (None: no crop).
        crop_high: its high corner (None: no crop).
    """
    causes = [c for i, r in enumerate(raw) if (c := _camera_cause(r, calibration, i))]
    if not causes:
        uncropped = CloudBuilder(calibration, 1)
        pts = uncropped.per_pixel(uncropped.to_metres(list(raw))).numpy()
        causes = [f"the cameras' points span {_extent(pts)} (world frame, metres) but the crop "
                  f"box is {_crop(crop_low, crop_high)}: widen or move {CROP_OPTION}, or check "
                  "camera_to_world (given as world-to-camera?)"]
    return RecordingError(
        f"{where}: frame {frame} has no point inside the crop box "
        f"(cameras {calibration.names}): {'; '.join(causes)}. Nothing was written")


def no_recorded_point_error(where: str, frame: int, points: np.ndarray | torch.Tensor,
                            crop_low: Sequence[float] | None,
                            crop_high: Sequence[float] | None) -> RecordingError:
    """The error for a recorded cloud (``(P, 3+)``) with no finite point inside the crop box."""
    pts = np.asarray(points[..., :3], dtype=np.float64)
    if not np.isfinite(pts).all(-1).any():
        cause = "the recorded cloud has no finite point (all NaN/inf)"
    else:
        cause = (f"its points span {_extent(pts)} but the crop box is "
                 f"{_crop(crop_low, crop_high)}: widen or move {CROP_OPTION} (points in "
                 "millimetres? set --cloud-scale 0.001)")
    return RecordingError(f"{where}: frame {frame} has no point inside the crop box: {cause}. "
                          "Nothing was written")
