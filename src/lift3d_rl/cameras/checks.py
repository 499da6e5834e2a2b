"""Plausibility checks of camera calibrations, in words that name the field and the fix.

Every reader of a calibration (:mod:`lift3d_rl.cameras.calibration`: one camera, a rig of
several) calls these functions, so what is refused on import is refused on deployment
too, with the same words. Each check returns what is wrong; the callers add the file and
the camera.

What can be decided from the numbers alone is an error: a principal point outside the
image, focal lengths that imply a field of view no depth camera has, a rotation that is a
reflection or not orthonormal, duplicate camera names or keys. What needs an assumption
about the scene is a warning (:func:`pose_warnings`, :func:`cross_camera_warnings`).

Examples:
    >>> intrinsics_problems(480, 640, 605.0, 605.0, 319.5, 239.5)
    []
    >>> rotation_problem(np.diag([1.0, 1.0, -1.0]))[:44]
    'the rotation part (top-left 3x3) of camera_t'
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np

__all__ = [
    "FOV_RANGE_DEG",
    "MAX_CAMERA_DISTANCE_M",
    "MAX_TABLE_DISAGREEMENT_M",
    "PLAUSIBLE_DEPTH_M",
    "CalibrationError",
    "check_depth_units",
    "cross_camera_warnings",
    "distance_warning",
    "image_size_from",
    "intrinsics_from_fields",
    "intrinsics_problems",
    "k_matrix",
    "matrix_field",
    "number",
    "pose_warnings",
    "rotation_problem",
]

FOV_RANGE_DEG = (10.0, 170.0)
"""Plausible horizontal and vertical fields of view of a depth camera, degrees. RealSense
D4xx/L515, Azure Kinect, ZED and Orbbec cameras lie between about 40 and 120 degrees; a
value outside this range is intrinsics of another image size, or in other units."""
MAX_CAMERA_DISTANCE_M = 10.0
"""A tabletop camera is this close to the robot base and the crop box (metres); further
away, the translation is most likely in millimetres."""
MAX_TABLE_DISAGREEMENT_M = 0.05
"""Two cameras that see the same table should place it at the same height (metres)."""

PLAUSIBLE_DEPTH_M = (0.03, 15.0)
"""Depth medians (metres) outside this range are not a tabletop scene seen by a depth
camera: almost always the wrong depth_scale (millimetres read as metres, or the reverse)."""


class CalibrationError(ValueError):
    """A calibration is missing, malformed, or does not fit the recorded frames."""


def number(value: Any, field: str) -> float:
    """``value`` as a finite float, or a ValueError naming ``field`` and the value."""
    if isinstance(value, bool) or value is None:
        raise ValueError(f"{field} must be a number; got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a number; got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{field} must be finite; got {value!r}")
    return out


def matrix_field(value: Any, field: str, shapes: Sequence[tuple[int, int]]) -> np.ndarray:
    """``value`` (nested lists of numbers) as a float64 matrix of one of ``shapes``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a matrix of numbers, given row by row; got "
                         f"{value!r}") from None
    if arr.shape not in shapes:
        want = " or ".join(f"{a}x{b}" for a, b in shapes)
        raise ValueError(f"{field} must be a {want} matrix (a list of rows); got shape "
                         f"{arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{field} holds NaN or inf")
    return arr


def image_size_from(value: Any) -> tuple[int, int]:
    """``image_size: [height, width]`` as two positive integers (errors name the field)."""
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 2:
        raise ValueError(f"image_size must be [height, width] in pixels; got {value!r}")
    h, w = (number(v, f"image_size[{i}]") for i, v in enumerate(value))
    if h != int(h) or w != int(w) or min(h, w) < 1:
        raise ValueError(f"image_size must be two positive integers [height, width]; got "
                         f"{list(value)}")
    return int(h), int(w)


def intrinsics_from_fields(d: Mapping[str, Any]) -> tuple[float, float, float, float]:
    """``fx, fy, cx, cy`` from ``intrinsics: {fx, fy, cx, cy}`` or a 3x3 ``K`` (pixels).

    Raises:
        ValueError: naming the field (a missing entry, a non-number, a K of another shape,
            or a K whose last row is not ``[0, 0, 1]``: transposed).
    """
    if "intrinsics" in d:
        k = d["intrinsics"]
        if not isinstance(k, Mapping):
            raise ValueError(f"intrinsics must be a mapping {{fx, fy, cx, cy}} (pixels); got "
                             f"{k!r} (a 3x3 matrix goes in 'K')")
        missing = [n for n in ("fx", "fy", "cx", "cy") if n not in k]
        if missing:
            raise ValueError(f"intrinsics lack {missing}")
        fx, fy, cx, cy = (number(k[n], f"intrinsics.{n}") for n in ("fx", "fy", "cx", "cy"))
        return fx, fy, cx, cy
    if "K" in d:  # a 3x3 camera matrix, as OpenCV writes it
        km = k_matrix(d["K"])
        return float(km[0, 0]), float(km[1, 1]), float(km[0, 2]), float(km[1, 2])
    raise ValueError("no 'intrinsics' ({fx, fy, cx, cy}) or 'K' (3x3); add one")


def k_matrix(value: Any) -> np.ndarray:
    """A ``(3, 3)`` camera matrix ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (pixels).

    Raises:
        ValueError: another shape, a non-number, or a last row other than ``[0, 0, 1]``
            (a transposed matrix).
    """
    km = matrix_field(value, "K", ((3, 3),))
    if not np.allclose(km[2], [0, 0, 1]):
        raise ValueError(f"K's last row must be [0, 0, 1]; got {km[2].tolist()} (a "
                         "transposed matrix? K is [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])")
    return km


def _fov_deg(size: int, focal: float) -> float:
    return math.degrees(2.0 * math.atan(size / (2.0 * focal)))


def intrinsics_problems(height: int, width: int, fx: float, fy: float, cx: float,
                        cy: float) -> list[str]:
    """What is implausible about pinhole intrinsics for a ``height x width`` image.

    Pixel centres are at integers (OpenCV), so the image spans ``[-0.5, W - 0.5]``; the
    principal point lies inside it for every real camera (and a cropped image). The
    fields of view ``2 atan(W / 2 fx)`` and ``2 atan(H / 2 fy)`` must lie in
    :data:`FOV_RANGE_DEG`.

    Returns:
        One sentence per problem (empty: plausible).
    """
    out = []
    if not (fx > 0 and fy > 0):
        return [f"fx, fy must be positive focal lengths in pixels; got fx={fx}, fy={fy}"]
    outside = [f"{name}={value:g} lies outside the image ({size} pixels {axis}: {name} must "
               f"be in [-0.5, {size - 0.5:g}], about {size / 2 - 0.5:g} when centred)"
               for name, value, size, axis in (("cx", cx, width, "wide"),
                                               ("cy", cy, height, "high"))
               if not -0.5 <= value <= size - 0.5]
    if outside:
        out.append(f"principal point {' and '.join(outside)}: intrinsics of another image "
                   f"size? (cx, cy fit an image of about {2 * (cx + 0.5):.0f}x"
                   f"{2 * (cy + 0.5):.0f} W x H; image_size is [{height}, {width}]); scale fx, "
                   "fy, cx, cy with the image, or fix image_size")
    lo, hi = FOV_RANGE_DEG
    for name, focal, size, which in (("fx", fx, width, "horizontal"),
                                     ("fy", fy, height, "vertical")):
        fov = _fov_deg(size, focal)
        if not lo <= fov <= hi:
            plausible = size / (2.0 * math.tan(math.radians(60.0) / 2.0))
            out.append(f"{name}={focal:g} pixels gives a {which} field of view of {fov:.1f} "
                       f"degrees over {size} pixels, not a depth camera's ({lo:g} to {hi:g}; "
                       f"60 degrees would be {name} = {plausible:.0f}): intrinsics of another "
                       "image size, or in other units (mm instead of pixels)?")
    return out


def rotation_problem(rot: np.ndarray) -> str | None:
    """Why the ``(3, 3)`` part of a camera pose is not a rotation, if it is not one."""
    rot = np.asarray(rot, dtype=np.float64)
    det = float(np.linalg.det(rot))
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-3):
        norms = np.linalg.norm(rot, axis=0).round(4).tolist()
        return ("the rotation part (top-left 3x3) of camera_to_world is not orthonormal (column "
                f"norms {norms}, determinant {det:.4g}): a scaled or sheared matrix, or rows "
                "typed wrong; re-export the extrinsics as a rigid transform")
    if det < 0:
        return ("the rotation part (top-left 3x3) of camera_to_world has determinant "
                f"{det:.3f}: a reflection (one axis flipped), not a rotation. A left-handed "
                "frame or a flipped axis: check the convention (opencv: +y down, +z forward; "
                "opengl: +y up, -z forward) and negate the flipped column")
    return None


def distance_warning(position: np.ndarray, point: Sequence[float] | np.ndarray, what: str
                     ) -> str | None:
    """A warning when the camera centre is more than :data:`MAX_CAMERA_DISTANCE_M` from
    ``point`` (the crop box centre, or the robot base without a box)."""
    dist = float(np.linalg.norm(np.asarray(point, np.float64) - np.asarray(position)))
    if dist <= MAX_CAMERA_DISTANCE_M:
        return None
    return (f"the camera centre {np.round(position, 3).tolist()} is {dist:.1f} m from {what}: "
            "a translation in millimetres? (camera_to_world's last column is in metres)")


def pose_warnings(position: np.ndarray, axis: np.ndarray, fov_deg: tuple[float, float],
                  box_low: Sequence[float], box_high: Sequence[float]) -> list[str]:
    """Heuristic checks that a camera looks at the workspace box (world frame, metres).

    A camera that records a workspace looks at it: the box centre lies within its field of
    view. A world-to-camera matrix given as ``camera_to_world``
    usually puts the camera elsewhere, looking away. The box may be larger than the view,
    so a miss is a warning, not an error.

    Args:
        position: ``(3,)`` camera centre in the world.
        axis: ``(3,)`` optical axis (the direction the camera looks) in the world.
        fov_deg: horizontal and vertical fields of view.
        box_low: crop box corner.
        box_high: crop box corner.

    Returns:
        One sentence per suspicion (empty: plausible).
    """
    low, high = np.asarray(box_low, np.float64), np.asarray(box_high, np.float64)
    centre = (low + high) / 2.0
    to_box = centre - np.asarray(position, np.float64)
    dist = float(np.linalg.norm(to_box))
    out = []
    if (far := distance_warning(position, centre, "the crop box centre")) is not None:
        out.append(far)
    elif dist > 1e-9:
        cos = float(np.dot(to_box / dist, axis / np.linalg.norm(axis)))
        off = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
        half = max(fov_deg) / 2.0
        if off > half:
            out.append(f"the crop box centre {np.round(centre, 3).tolist()} is {off:.0f} degrees "
                       f"off the optical axis (the view reaches {half:.0f} degrees)"
                       + (": behind the camera" if off > 90 else ""))
    return out


MIN_TABLE_SHARE = 0.25  # of a camera's in-box points, for its densest layer to be a table
MIN_TABLE_SPAN_M = 0.15  # the layer's extent in x and in y (5th-95th percentile)


def _table_height(points: np.ndarray, bin_m: float = 0.01) -> float | None:
    """The height of the most populated horizontal layer when it looks like a table: at
    least :data:`MIN_TABLE_SHARE` of the points, spread over :data:`MIN_TABLE_SPAN_M` in x
    and in y. None when no layer does (e.g. the crop box cuts the table away and leaves
    objects, whose tops differ between viewpoints): then nothing is compared."""
    pts = points[np.isfinite(points).all(1)]
    z = pts[:, 2]
    if z.size < 50:
        return None
    edges = np.arange(z.min(), z.max() + 2 * bin_m, bin_m)
    counts, edges = np.histogram(z, bins=edges)
    i = int(np.argmax(counts))
    layer = pts[(z >= edges[i]) & (z <= edges[i + 1])]
    if len(layer) < MIN_TABLE_SHARE * len(pts):
        return None
    span = np.percentile(layer[:, :2], 95, axis=0) - np.percentile(layer[:, :2], 5, axis=0)
    if (span < MIN_TABLE_SPAN_M).any():
        return None
    return float((edges[i] + edges[i + 1]) / 2)


def cross_camera_warnings(clouds: Mapping[str, np.ndarray], *,
                          box_low: Sequence[float] | None = None,
                          box_high: Sequence[float] | None = None,
                          tolerance_m: float = MAX_TABLE_DISAGREEMENT_M) -> list[str]:
    """Heuristic: cameras of one scene place its table at one height (world z up).

    Each camera's first frame, back-projected to the world and cut to the crop box (when
    given: outside it, one camera may see more floor than table), has its densest horizontal
    layer at the table top (a tabletop scene seen from above). When two cameras disagree
    by more than ``tolerance_m``, one ``camera_to_world`` is likely wrong (inverted,
    relative to another frame, or in other units). Scenes without a dominant horizontal
    surface, or worlds whose z is not up, can give false alarms: hence a warning.

    Args:
        clouds: ``{camera: (N, 3)}`` world points of one frame per camera (metres).
        box_low: crop box corner (world frame).
        box_high: crop box corner.
        tolerance_m: allowed disagreement.
    """
    def in_box(p: np.ndarray) -> np.ndarray:
        if box_low is None or box_high is None:
            return p
        return p[np.all((p >= np.asarray(box_low)) & (p <= np.asarray(box_high)), axis=1)]

    heights = {n: h for n, p in clouds.items()
               if (h := _table_height(in_box(np.asarray(p, np.float64)))) is not None}
    if len(heights) < 2:
        return []
    lo, hi = min(heights, key=heights.__getitem__), max(heights, key=heights.__getitem__)
    if heights[hi] - heights[lo] <= tolerance_m:
        return []
    listed = ", ".join(f"{n} z={h:.3f} m" for n, h in heights.items())
    return [f"the cameras disagree on where the table is (its densest horizontal layer: "
            f"{listed}; {heights[hi] - heights[lo]:.2f} m apart): the camera_to_world of "
            f"{lo!r} or {hi!r} is likely wrong (inverted, relative to another frame, or in "
            "other units). This check assumes a tabletop scene with world z up"]


class DepthUnits(Protocol):
    """What :func:`check_depth_units` reads of a camera's calibration."""

    @property
    def name(self) -> str: ...
    @property
    def height(self) -> int: ...
    @property
    def width(self) -> int: ...
    @property
    def depth_scale(self) -> float: ...


def check_depth_units(raw: np.ndarray, cal: DepthUnits, *, source: str,
                      calibration_file: str | None = None) -> None:
    """Raise when stored depth values do not fit the stated units or image size.

    Args:
        raw: ``(..., H, W)`` depth values as stored (before ``depth_scale``).
        cal: the camera's calibration.
        source: the file the frames came from (named in the message).
        calibration_file: the calibration file (named in the message).

    Raises:
        CalibrationError: frames of another size than ``image_size``, no valid reading at
            all, or a median depth outside
            :data:`PLAUSIBLE_DEPTH_M` (names the depth_scale
            that would fit).
    """
    cal_file = calibration_file or "the calibration file"
    hw = tuple(np.shape(raw)[-2:])
    if hw != (cal.height, cal.width):
        raise CalibrationError(
            f"{source}: depth frames of camera {cal.name!r} are {hw[0]}x{hw[1]} (HxW) but "
            f"{cal_file} says image_size [{cal.height}, {cal.width}]; fix image_size (and "
            "scale the intrinsics with the image) or use the frames the camera was "
            "calibrated at")
    vals = np.asarray(raw, dtype=np.float64)
    vals = vals[np.isfinite(vals) & (vals > 0)]
    if vals.size == 0:
        raise CalibrationError(f"{source}: camera {cal.name!r} has no valid depth reading "
                               "(all 0/NaN); wrong depth key, or a broken recording")
    median = float(np.median(vals)) * cal.depth_scale
    lo, hi = PLAUSIBLE_DEPTH_M
    if lo <= median <= hi:
        return
    typical = float(np.median(vals))
    fit = 1.0 if 0.1 <= typical <= 5 else 0.001 if 100 <= typical <= 5000 else None
    hint = (f"set depth_scale: {fit} for camera {cal.name!r} in {cal_file}" if fit is not None
            else f"check depth_scale of camera {cal.name!r} in {cal_file} (metres per unit)")
    kind = "millimetres read as metres?" if median > hi else "metres scaled as millimetres?"
    raise CalibrationError(
        f"{source}: depth of camera {cal.name!r} has median {median:.4g} m with depth_scale "
        f"{cal.depth_scale} (stored median {typical:.4g}): not a plausible scene depth "
        f"({kind}); {hint}")
