"""One camera's calibration: intrinsics, pose, depth units and axes; read, written, compared.

What a user of a real camera has (RealSense intrinsics, a hand-eye calibration): ``fx, fy,
cx, cy`` in pixels (OpenCV's pixel convention: the centre of pixel ``(u, v)`` is at
``(u, v)``, so a centred principal point is ``cx = (W - 1) / 2``), the camera-to-world pose
(world = the robot base frame, or the simulator's world) in the camera axes of
``convention`` (:mod:`lift3d_rl.cameras.conventions`), metres per stored depth unit and
the range of valid depths. :meth:`CameraCalibration.camera` turns it into the
:class:`~lift3d_rl.cameras.pinhole.CalibratedCamera` that
:func:`~lift3d_rl.cameras.pinhole.backproject` (and the env stack's ``DepthToPointCloud``)
uses exactly like a simulator camera; :meth:`CameraCalibration.from_pinhole` goes the other
way (the back-projection of both is the same, bit for bit). Several cameras of one scene
are a :class:`~lift3d_rl.cameras.rig.CameraRig`.

One camera has two written layouts, both read by :meth:`CameraCalibration.from_dict`:
:meth:`~CameraCalibration.to_dict`, the camera on its own (a run's ``calibration.json``,
the policy server's wire: ``width``, ``height``, ``intrinsics`` as the 3x3 ``K``,
``max_depth``), and :meth:`~CameraCalibration.to_entry`, its entry in a rig file
(``image_size: [H, W]``, ``intrinsics: {fx, fy, cx, cy}``, ``depth_range``, ``key``).

Defaults: a camera built in code measures depth in millimetres (``depth_scale`` 0.001, the
RealSense unit) unless told otherwise; a file or a dict must state ``depth_scale`` (a
wrong unit scales every cloud by 1000, silently); a simulator camera
(:meth:`~CameraCalibration.from_pinhole`) renders metres (1.0).

Examples:
    >>> cal = CameraCalibration(name="front", height=2, width=2, fx=1.0, fy=1.0, cx=0.5,
    ...                         cy=0.5, camera_to_world=np.eye(4))
    >>> cal.camera().rays_world().shape
    (3, 4)
    >>> CameraCalibration.from_dict(cal.to_dict()) == cal
    True
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lift3d_rl.cameras.checks import (
    CalibrationError,
    intrinsics_problems,
    k_matrix,
    pose_warnings,
    rotation_problem,
)
from lift3d_rl.cameras.conventions import (
    CONVENTIONS,
    FLIP_YZ,
    FRAMES,
    to_opencv,
    to_opengl,
)
from lift3d_rl.cameras.fields import FIELDS, missing_fields, parse_fields
from lift3d_rl.cameras.io import read_mapping_file, write_mapping_file
from lift3d_rl.cameras.pinhole import CalibratedCamera, PinholeCamera

__all__ = ["DEFAULT_DEPTH_SCALE", "CameraCalibration", "as_camera"]

DEFAULT_DEPTH_SCALE = 0.001
"""Metres per stored depth unit of a camera built in code (uint16 millimetres)."""
_FORMAT = "the format: lift3d_rl.cameras.calibration; docs/real-robots.md, 'Calibration'"


def _pose_matrix(value: Any, name: str) -> np.ndarray:
    """``camera_to_world`` as a read-only float64 4x4 (a 3x4 gets its last row)."""
    try:
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"camera {name!r}: camera_to_world must be a 4x4 matrix of "
                               f"numbers, given row by row; got {value!r}") from None
    if m.shape == (3, 4):
        m = np.vstack([m, [0, 0, 0, 1]])
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise CalibrationError(f"camera {name!r}: camera_to_world must be a finite 4x4 (or "
                               f"3x4) matrix; got shape {m.shape}")
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-6):
        raise CalibrationError(f"camera {name!r}: the last row of camera_to_world must be "
                               f"[0, 0, 0, 1]; got {m[3].tolist()} (a transposed matrix? give "
                               "it row by row)")
    if (why := rotation_problem(m[:3, :3])) is not None:
        raise CalibrationError(f"camera {name!r}: {why}")
    m.setflags(write=False)
    return m


@dataclass(frozen=True, eq=False)
class CameraCalibration:
    """One camera: image size, pinhole intrinsics, pose, depth units, axes.

    Two calibrations are equal when they describe the same camera (geometry and units);
    ``name``, ``key`` and ``rgb_key`` are labels and do not count.

    Args:
        name: the camera's name (in a rig, unique).
        height: image height in pixels.
        width: image width in pixels.
        fx: focal length along x, pixels.
        fy: focal length along y, pixels.
        cx: principal point x, pixels (OpenCV: pixel centres at integers).
        cy: principal point y, pixels.
        camera_to_world: ``(4, 4)`` (or ``(3, 4)``) pose in the world (robot base) frame,
            metres, row by row; its rotation's columns are the camera axes in
            ``convention``. Stored as a read-only float64 ``(4, 4)`` array.
        convention: ``"opencv"`` or ``"opengl"`` camera axes (aliases are read from files
            only, :meth:`from_dict`).
        depth_scale: metres per stored depth unit (RealSense D4xx: 0.001, L515: 0.00025).
        depth_range: ``(min, max)`` metres; readings outside (and 0 = no reading) are no
            point.
        key: the dataset feature that holds this camera's depth (a rig's cameras).
        rgb_key: the dataset feature of its colour image, aligned with the depth.
    """

    name: str
    height: int
    width: int
    fx: float
    fy: float
    cx: float
    cy: float
    camera_to_world: Any = field(default_factory=lambda: np.eye(4))
    convention: str = "opencv"
    depth_scale: float = DEFAULT_DEPTH_SCALE
    depth_range: tuple[float, float] = (0.0, math.inf)
    key: str | None = None
    rgb_key: str | None = None

    def __post_init__(self) -> None:
        where = f"camera {self.name!r}"
        object.__setattr__(self, "camera_to_world", _pose_matrix(self.camera_to_world,
                                                                 self.name))
        if self.convention not in CONVENTIONS:
            raise CalibrationError(f"{where}: unknown convention {self.convention!r}; expected "
                                   f"one of {list(CONVENTIONS)}")
        if min(self.height, self.width) < 1:
            raise CalibrationError(f"{where}: image_size must be positive; got "
                                   f"{self.height}x{self.width} (H x W)")
        if not (self.fx > 0 and self.fy > 0 and math.isfinite(self.fx + self.fy + self.cx
                                                               + self.cy)):
            raise CalibrationError(f"{where}: intrinsics need finite fx, fy > 0 and finite cx, "
                                   f"cy (pixels); got fx={self.fx}, fy={self.fy}, cx={self.cx}, "
                                   f"cy={self.cy}")
        problems = intrinsics_problems(self.height, self.width, self.fx, self.fy, self.cx,
                                       self.cy)
        if problems:
            raise CalibrationError(f"{where}: " + "; ".join(problems))
        if not (math.isfinite(self.depth_scale) and self.depth_scale > 0):
            raise CalibrationError(f"{where}: depth_scale must be > 0 (metres per stored depth "
                                   f"unit, e.g. 0.001 for millimetres); got {self.depth_scale}")
        lo, hi = (float(v) for v in self.depth_range)
        if not 0 <= lo < hi:
            raise CalibrationError(f"{where}: depth_range must be [min, max] metres with "
                                   f"0 <= min < max; got {self.depth_range}")
        object.__setattr__(self, "depth_range", (lo, hi))

    def _identity(self) -> tuple[Any, ...]:
        return (self.height, self.width, self.fx, self.fy, self.cx, self.cy,
                tuple(self.camera_to_world.ravel().tolist()), self.convention,
                self.depth_scale, self.depth_range)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CameraCalibration):
            return NotImplemented
        return self._identity() == other._identity()

    def __hash__(self) -> int:
        return hash(self._identity())

    # -- construction --------------------------------------------------------------------
    @classmethod
    def from_matrices(cls, intrinsics: Any, camera_to_world: Any, width: int, height: int, *,
                      convention: str = "opencv", depth_scale: float = DEFAULT_DEPTH_SCALE,
                      max_depth: float | None = None, name: str = "camera"
                      ) -> CameraCalibration:
        """From a ``(3, 3)`` intrinsic matrix ``K`` and a ``(4, 4)`` camera-to-world pose."""
        try:
            k = k_matrix(intrinsics)
        except ValueError as err:
            raise CalibrationError(f"camera {name!r}: {err}") from None
        return cls(name=name, height=int(height), width=int(width), fx=float(k[0, 0]),
                   fy=float(k[1, 1]), cx=float(k[0, 2]), cy=float(k[1, 2]),
                   camera_to_world=camera_to_world, convention=convention,
                   depth_scale=float(depth_scale),
                   depth_range=(0.0, math.inf if max_depth is None else float(max_depth)))

    @classmethod
    def from_pinhole(cls, camera: PinholeCamera, name: str = "camera", *,
                     convention: str = "opencv", depth_scale: float = 1.0,
                     depth_range: Sequence[float] | None = None,
                     key: str | None = None) -> CameraCalibration:
        """A simulator camera written the way a real one is calibrated.

        The pose is that of the *stored* (upright) image, so a MuJoCo camera mounted upside
        down gets the rolled rotation its upright frames were taken with; ``fx = fy = f``,
        the principal point at the image centre. ``depth_range`` defaults to what
        ``DepthToPointCloud`` keeps: up to half the far plane.
        """
        if isinstance(camera, CalibratedCamera):
            raise TypeError("already a calibrated camera; keep its CameraCalibration")
        rot = np.asarray(camera.rotation, dtype=np.float64)
        if camera.upside_down:  # the stored image is the render rotated by 180 degrees
            rot = rot @ np.diag([-1.0, -1.0, 1.0])
        pose = np.eye(4)
        pose[:3, :3] = to_opencv(rot, "opengl") if convention == "opencv" else rot
        pose[:3, 3] = camera.position
        if depth_range is None:
            depth_range = (0.0, camera.far * 0.5 if math.isfinite(camera.far) else math.inf)
        f = camera.focal
        return cls(name=name, height=camera.height, width=camera.width, fx=f, fy=f,
                   cx=camera.width / 2 - 0.5, cy=camera.height / 2 - 0.5, camera_to_world=pose,
                   convention=convention, depth_scale=depth_scale,
                   depth_range=(float(depth_range[0]), float(depth_range[1])), key=key)

    def replace(self, **changes: Any) -> CameraCalibration:
        """A copy with ``changes`` (checked like a new calibration)."""
        return dataclasses.replace(self, **changes)

    # -- geometry ------------------------------------------------------------------------
    @property
    def intrinsics(self) -> np.ndarray:
        """``(3, 3)`` ``K``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def pose(self) -> np.ndarray:
        """A writable copy of ``camera_to_world`` (edit it, then :meth:`replace`)."""
        return np.array(self.camera_to_world)

    @property
    def rotation_opengl(self) -> np.ndarray:
        """``(3, 3)`` camera-to-world rotation in OpenGL/MuJoCo camera axes."""
        return to_opengl(self.camera_to_world[:3, :3], self.convention)

    @property
    def rotation_opencv(self) -> np.ndarray:
        """``(3, 3)`` camera-to-world rotation in OpenCV camera axes."""
        return to_opencv(self.camera_to_world[:3, :3], self.convention)

    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view, degrees."""
        return (math.degrees(2 * math.atan(self.width / (2 * self.fx))),
                math.degrees(2 * math.atan(self.height / (2 * self.fy))))

    def camera(self, *, frame: str = "world") -> CalibratedCamera:
        """The :class:`CalibratedCamera` to back-project this camera's depth.

        Args:
            frame: ``"world"`` (the calibrated pose) or ``"camera"`` (identity pose in
                OpenCV axes: clouds in this camera's own optical frame).
        """
        if frame not in FRAMES:
            raise CalibrationError(f"unknown frame {frame!r}; expected one of {list(FRAMES)}")
        if frame == "camera":
            pos, rot = np.zeros(3), FLIP_YZ
        else:
            pos, rot = self.camera_to_world[:3, 3], self.rotation_opengl
        fovy = math.degrees(2 * math.atan(self.height / (2 * self.fy)))
        base = PinholeCamera.from_arrays(fovy, self.height, self.width,
                                         [float(v) for v in pos], rot)
        return CalibratedCamera(base.fovy, base.height, base.width, base.position, base.rotation,
                                float(self.depth_range[1]) * 2.0, float(self.fx),
                                float(self.fy), float(self.cx), float(self.cy))

    def scaled(self, height: int, width: int) -> CameraCalibration:
        """The calibration of the same camera with frames resized to ``height x width``."""
        sx, sy = width / self.width, height / self.height
        return self.replace(height=int(height), width=int(width), fx=self.fx * sx,
                            fy=self.fy * sy, cx=(self.cx + 0.5) * sx - 0.5,
                            cy=(self.cy + 0.5) * sy - 0.5)

    def to_metres(self, raw: np.ndarray) -> np.ndarray:
        """Stored depth values -> float32 metres, out-of-range readings set to 0."""
        d = np.asarray(raw).astype(np.float32) * np.float32(self.depth_scale)
        lo, hi = self.depth_range
        d[~np.isfinite(d) | (d < lo) | (d > hi)] = 0.0
        return d

    def pose_warnings(self, box_low: Sequence[float], box_high: Sequence[float]) -> list[str]:
        """Heuristic: does this camera look at the crop box? (see
        :func:`~lift3d_rl.cameras.checks.pose_warnings`). When the inverse of
        ``camera_to_world`` would, the sentence says to invert it. Callers name the camera."""
        def found(cal: CameraCalibration) -> list[str]:
            return pose_warnings(cal.camera_to_world[:3, 3], cal.rotation_opencv[:, 2],
                                 cal.fov_deg(), box_low, box_high)

        problems = found(self)
        if not problems:
            return []
        inverse = self.replace(camera_to_world=np.linalg.inv(self.camera_to_world))
        hint = ("its inverse would place the camera at "
                f"{np.round(inverse.camera_to_world[:3, 3], 3).tolist()} looking at the box: "
                "camera_to_world is probably world-to-camera; invert it"
                if not found(inverse) else
                "check camera_to_world (world-to-camera given? relative to another frame? "
                "millimetres?) and the crop box")
        return ["; ".join(problems) + f"; {hint}"]

    def differences(self, other: CameraCalibration, *, position_m: float = 0.005,
                    angle_deg: float = 0.5, focal_rel: float = 0.005,
                    centre_px: float = 1.0) -> list[str]:
        """What differs from ``other`` beyond the tolerances, in words (empty: the same)."""
        out = []
        if (self.width, self.height) != (other.width, other.height):
            out.append(f"image size {self.width}x{self.height} vs {other.width}x{other.height}")
        for name in ("fx", "fy"):
            a, b = getattr(self, name), getattr(other, name)
            if abs(a - b) > focal_rel * abs(b):
                out.append(f"{name} {a:.2f} vs {b:.2f} px")
        for name in ("cx", "cy"):
            a, b = getattr(self, name), getattr(other, name)
            if abs(a - b) > centre_px:
                out.append(f"{name} {a:.2f} vs {b:.2f} px")
        mine, theirs = self.camera_to_world[:3, 3], other.camera_to_world[:3, 3]
        dist = float(np.linalg.norm(mine - theirs))
        if dist > position_m:
            out.append(f"camera position {np.round(mine, 4).tolist()} vs "
                       f"{np.round(theirs, 4).tolist()} m ({dist * 100:.1f} cm apart)")
        rel = self.rotation_opengl.T @ other.rotation_opengl
        angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(rel) - 1) / 2))))
        if angle > angle_deg:
            out.append(f"camera orientation {angle:.2f} degrees apart")
        return out

    # -- files and the wire --------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The camera on its own, plain lists and numbers (JSON, YAML, msgpack)."""
        hi = self.depth_range[1]
        return {"width": self.width, "height": self.height,
                "intrinsics": self.intrinsics.tolist(),
                "camera_to_world": self.camera_to_world.tolist(),
                "convention": self.convention, "depth_scale": self.depth_scale,
                "max_depth": None if math.isinf(hi) else hi}

    def to_entry(self) -> dict[str, Any]:
        """The camera's entry in a rig file (its name is the entry's key)."""
        out: dict[str, Any] = {
            "image_size": [self.height, self.width],
            "intrinsics": {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy},
            "convention": self.convention,
            "camera_to_world": self.camera_to_world.tolist(),
            "depth_scale": self.depth_scale,
            "depth_range": [self.depth_range[0],
                            None if math.isinf(self.depth_range[1]) else self.depth_range[1]],
        }
        if self.key is not None:
            out["key"] = self.key
        if self.rgb_key is not None:
            out["rgb_key"] = self.rgb_key
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, name: str | None = None,
                  source: str | None = None, require_pose: bool = True) -> CameraCalibration:
        """Read either layout (:meth:`to_dict`, :meth:`to_entry`; also ``fx, fy, cx, cy``
        at the top level, or a 3x3 ``K``).

        Args:
            d: the mapping.
            name: the camera's name (a rig entry's key; else ``d["name"]`` or "camera").
            source: the file it came from (named in messages).
            require_pose: whether ``camera_to_world`` must be given (a rig's entry may
                omit it: identity, for clouds in the camera's own frame).

        Raises:
            CalibrationError: naming the source, the camera and the field to fix.
        """
        label = name if name is not None else (
            str(d.get("name", "camera")) if isinstance(d, Mapping) else "camera")
        where = f"{source + ': ' if source else ''}camera {label!r}"
        if not isinstance(d, Mapping):
            raise CalibrationError(f"{where} must be a mapping of fields")
        if unknown := sorted(set(d) - FIELDS):
            raise CalibrationError(f"{where}: unknown calibration entries {unknown}; expected "
                                   f"{sorted(FIELDS)}")
        if missing := missing_fields(d, require_pose=require_pose):
            also = f"; it also lacks {', '.join(missing[1:])}" if len(missing) > 1 else ""
            raise CalibrationError(f"{where} has no {missing[0]!r}{also}; add it ({_FORMAT})")
        try:
            return cls(name=str(label), **parse_fields(d))
        except CalibrationError as err:  # raised by __post_init__, naming the camera
            raise CalibrationError(f"{source}: {err}" if source else str(err)) from None
        except ValueError as err:
            raise CalibrationError(f"{where}: {err}") from None

    @classmethod
    def load(cls, path: str | os.PathLike) -> CameraCalibration:
        """Read one camera from a JSON or YAML file (either layout)."""
        path = Path(path)
        if not path.is_file():
            raise CalibrationError(f"no calibration file at {path}: write the camera's "
                                   "intrinsics, camera_to_world and depth_scale there "
                                   f"({_FORMAT})")
        try:
            data = read_mapping_file(path, path.read_text())
        except ValueError as err:  # invalid JSON/YAML, or a key given twice
            raise CalibrationError(str(err)) from None
        if not isinstance(data, Mapping):
            raise CalibrationError(f"{path}: a calibration file holds one mapping; got "
                                   f"{type(data).__name__}")
        return cls.from_dict(data, source=str(path))

    def save(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_dict` (JSON for a ``.json`` path, else YAML), atomically."""
        return write_mapping_file(self.to_dict(), path)


def as_camera(value: Any) -> CameraCalibration | PinholeCamera:
    """One camera as given: a :class:`CameraCalibration`, a simulator
    :class:`~lift3d_rl.cameras.pinhole.PinholeCamera` (used as it is), a mapping of either
    layout, or a JSON/YAML file of one."""
    if isinstance(value, CameraCalibration | PinholeCamera):
        return value
    if isinstance(value, Mapping):
        return CameraCalibration.from_dict(value)
    if isinstance(value, str | os.PathLike):
        return CameraCalibration.load(value)
    raise TypeError(f"expected a CameraCalibration, a PinholeCamera, a dict or a calibration "
                    f"file; got {type(value).__name__}")
