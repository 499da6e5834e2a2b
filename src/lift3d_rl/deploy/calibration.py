"""A camera calibration as robot people write it: intrinsics, extrinsics, depth scale, axes.

:class:`Calibration` is what a user of a real camera has (RealSense intrinsics, a
hand-eye calibration): ``fx, fy, cx, cy`` in pixels (OpenCV's pixel convention: the centre
of pixel ``(u, v)`` is at ``(u, v)``), the camera-to-world transform (world = the robot
base frame, or the simulator's world), metres per depth unit, and the axes of the camera
frame:

* ``"opencv"``: x right, y down, z forward (RealSense, OpenCV, most calibration tools);
* ``"opengl"``: x right, y up, looking along -z (MuJoCo, OpenGL, Blender).

A rotation converts between the two by flipping the camera's y and z axes
(``R_opengl = R_opencv @ diag(1, -1, -1)``). :meth:`Calibration.camera` turns it into the
camera model the env stack's :class:`~lift3d_rl.envs.transforms.DepthToPointCloud`
back-projects with, so a robot's depth image goes through exactly the transforms the
simulator's did; :meth:`Calibration.from_camera` writes a simulator camera in these terms
(the back-projection of both is the same, bit for bit).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lift3d_rl.atomic import atomic_path
from lift3d_rl.data.calibration import (  # one camera model and one set of checks
    CalibratedCamera,
    CalibrationError,
)
from lift3d_rl.data.calibration_checks import (
    image_size_from,
    intrinsics_problems,
    number,
    pose_warnings,
    read_mapping_file,
    rotation_problem,
)
from lift3d_rl.envs.cameras import PinholeCamera

__all__ = ["CONVENTIONS", "CalibratedCamera", "Calibration", "as_calibration"]

CONVENTIONS: tuple[str, ...] = ("opencv", "opengl")
_FLIP_YZ = np.diag([1.0, -1.0, -1.0])


def _matrix(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"calibration {name} must be a {shape} matrix of numbers, given "
                               f"row by row; got {value!r}") from None
    if arr.shape != shape or not np.isfinite(arr).all():
        raise ValueError(f"calibration {name} must be a finite {shape} matrix; got shape "
                         f"{arr.shape}" + ("" if arr.shape != shape else " with NaN/inf"))
    return arr


@dataclass(frozen=True)
class Calibration:
    """One camera: image size, pinhole intrinsics, pose in the world, depth units, axes.

    Args:
        width: image width in pixels.
        height: image height in pixels.
        fx: focal length along x, pixels.
        fy: focal length along y, pixels.
        cx: principal point x, pixels (OpenCV convention: pixel centres at integers).
        cy: principal point y, pixels.
        camera_to_world: ``(4, 4)`` pose of the camera in the world (robot base) frame,
            rows of floats; its rotation's columns are the camera axes in ``convention``.
        convention: ``"opencv"`` or ``"opengl"`` camera axes (see the module docstring).
        depth_scale: metres per depth unit (RealSense uint16: usually 0.001).
        max_depth: readings at or beyond this many metres are no point (``None``: no
            limit; the run's crop box still applies).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    camera_to_world: tuple[tuple[float, ...], ...]
    convention: str = "opencv"
    depth_scale: float = 1.0
    max_depth: float | None = None

    def __post_init__(self) -> None:
        if self.convention not in CONVENTIONS:
            raise ValueError(f"unknown camera convention {self.convention!r}; expected one of "
                             f"{list(CONVENTIONS)}")
        if self.width < 1 or self.height < 1:
            raise ValueError(f"calibration image size must be positive; got "
                             f"{self.width}x{self.height}")
        if not all(math.isfinite(v) and v > 0 for v in (self.fx, self.fy)):
            raise ValueError(f"focal lengths fx, fy must be positive pixels; got {self.fx}, "
                             f"{self.fy}")
        if not (math.isfinite(self.depth_scale) and self.depth_scale > 0):
            raise ValueError(f"depth_scale must be positive (metres per unit); got "
                             f"{self.depth_scale}")
        problems = intrinsics_problems(self.height, self.width, self.fx, self.fy, self.cx,
                                       self.cy)
        if problems:
            raise CalibrationError("calibration intrinsics: " + "; ".join(problems))
        pose = _matrix(self.camera_to_world, (4, 4), "camera_to_world")
        if (why := rotation_problem(pose[:3, :3])) is not None:
            raise CalibrationError(f"calibration: {why}")

    # -- construction ------------------------------------------------------------------
    @classmethod
    def from_matrices(cls, intrinsics: Any, camera_to_world: Any, width: int, height: int, *,
                      convention: str = "opencv", depth_scale: float = 1.0,
                      max_depth: float | None = None) -> Calibration:
        """From a ``(3, 3)`` intrinsic matrix ``K`` and a ``(4, 4)`` camera-to-world pose."""
        k = _matrix(intrinsics, (3, 3), "intrinsics (K)")
        if not np.allclose(k[2], [0, 0, 1]):
            raise CalibrationError(
                f"calibration intrinsics (K): the last row must be [0, 0, 1]; got "
                f"{k[2].tolist()} (a transposed matrix? K is [[fx, 0, cx], [0, fy, cy], "
                "[0, 0, 1]])")
        pose = _matrix(camera_to_world, (4, 4), "camera_to_world")
        return cls(int(width), int(height), float(k[0, 0]), float(k[1, 1]), float(k[0, 2]),
                   float(k[1, 2]), tuple(tuple(float(x) for x in row) for row in pose),
                   convention, float(depth_scale),
                   None if max_depth is None else float(max_depth))

    @classmethod
    def from_camera(cls, camera: PinholeCamera, *, convention: str = "opencv") -> Calibration:
        """A simulator camera (:func:`~lift3d_rl.envs.camera_from_mujoco`) as a calibration of
        its upright image: ``fx = fy = f``, principal point at the image centre, far plane
        as ``max_depth``."""
        if isinstance(camera, CalibratedCamera):
            raise TypeError("already a calibrated camera; keep its Calibration")
        rot = np.asarray(camera.rotation, dtype=np.float64)
        if camera.upside_down:  # the stored image is the render rotated by 180 degrees
            rot = rot @ np.diag([-1.0, -1.0, 1.0])
        if convention == "opencv":
            rot = rot @ _FLIP_YZ
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rot, camera.position
        f = camera.focal
        far = camera.far * 0.5 if math.isfinite(camera.far) else None  # DepthToPointCloud's
        return cls.from_matrices([[f, 0, camera.width / 2 - 0.5], [0, f, camera.height / 2 - 0.5],
                                  [0, 0, 1]], pose, camera.width, camera.height,
                                 convention=convention, max_depth=far)

    # -- views -------------------------------------------------------------------------
    @property
    def intrinsics(self) -> np.ndarray:
        """``(3, 3)`` ``K``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def pose(self) -> np.ndarray:
        """``(4, 4)`` camera-to-world, in this calibration's convention."""
        return np.asarray(self.camera_to_world, dtype=np.float64)

    def opengl_rotation(self) -> np.ndarray:
        """``(3, 3)`` camera-to-world rotation in OpenGL (MuJoCo) axes."""
        rot = self.pose[:3, :3]
        return rot @ _FLIP_YZ if self.convention == "opencv" else rot

    def camera(self) -> CalibratedCamera:
        """The camera model the env stack's ``DepthToPointCloud`` back-projects with."""
        rot = self.opengl_rotation()
        far = 2.0 * self.max_depth if self.max_depth is not None else float("inf")
        fovy = math.degrees(2.0 * math.atan(self.height / 2.0 / self.fy))
        base = PinholeCamera.from_arrays(fovy, self.height, self.width,
                                         self.pose[:3, 3].tolist(), rot, far)
        return CalibratedCamera(base.fovy, base.height, base.width, base.position,
                                base.rotation, base.far, fx=self.fx, fy=self.fy, cx=self.cx,
                                cy=self.cy)

    def pose_warnings(self, box_low: Sequence[float], box_high: Sequence[float]) -> list[str]:
        """Heuristic: does the camera look at the crop box? (as on import, see
        :func:`~lift3d_rl.data.calibration_checks.pose_warnings`); names the inverse when
        it would."""
        def found(cal: Calibration) -> list[str]:
            fov = (math.degrees(2 * math.atan(cal.width / (2 * cal.fx))),
                   math.degrees(2 * math.atan(cal.height / (2 * cal.fy))))
            return pose_warnings(cal.pose[:3, 3], -cal.opengl_rotation()[:, 2], fov,
                                 box_low, box_high)

        problems = found(self)
        if not problems:
            return []
        inverse = self.replace(camera_to_world=tuple(map(tuple, np.linalg.inv(self.pose))))
        hint = ("its inverse would look at the box: camera_to_world is probably "
                "world-to-camera; invert it" if not found(inverse) else
                "check camera_to_world (world-to-camera given? another frame? millimetres?)")
        return ["calibration: " + "; ".join(problems) + f"; {hint}"]

    def replace(self, **changes: Any) -> Calibration:
        return dataclasses.replace(self, **changes)

    def differences(self, other: Calibration, *, position_m: float = 0.005,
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
        dist = float(np.linalg.norm(self.pose[:3, 3] - other.pose[:3, 3]))
        if dist > position_m:
            out.append(f"camera position {np.round(self.pose[:3, 3], 4).tolist()} vs "
                       f"{np.round(other.pose[:3, 3], 4).tolist()} m ({dist * 100:.1f} cm apart)")
        rel = self.opengl_rotation().T @ other.opengl_rotation()
        angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(rel) - 1) / 2))))
        if angle > angle_deg:
            out.append(f"camera orientation {angle:.2f} degrees apart")
        return out

    # -- files and the wire --------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain lists and numbers (JSON, YAML, msgpack)."""
        return {"width": self.width, "height": self.height,
                "intrinsics": self.intrinsics.tolist(), "camera_to_world": self.pose.tolist(),
                "convention": self.convention, "depth_scale": self.depth_scale,
                "max_depth": self.max_depth}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Calibration:
        """Inverse of :meth:`to_dict`; also reads the one-camera entries of a dataset's
        calibration file (``image_size: [H, W]``, ``intrinsics: {fx, fy, cx, cy}`` or
        ``K``, ``depth_range: [min, max]``; ``name``, ``key`` and ``rgb_key`` are ignored).

        Raises:
            ValueError: a missing or unknown entry (named).
        """
        known = {"width", "height", "image_size", "intrinsics", "K", "fx", "fy", "cx", "cy",
                 "camera_to_world", "convention", "depth_scale", "max_depth", "depth_range",
                 "name", "key", "rgb_key"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown calibration entries {unknown}; expected {sorted(known)}")
        missing = [] if "camera_to_world" in d else ["camera_to_world"]
        if "image_size" in d:
            height, width = image_size_from(d["image_size"])
        elif "width" in d and "height" in d:
            height, width = image_size_from([d["height"], d["width"]])
        else:
            missing.append("width and height (or image_size [H, W])")
        k = d.get("intrinsics", d.get("K"))
        if isinstance(k, Mapping):
            k = {n: k.get(n) for n in ("fx", "fy", "cx", "cy")}
        elif k is None and all(n in d for n in ("fx", "fy", "cx", "cy")):
            k = {n: d[n] for n in ("fx", "fy", "cx", "cy")}
        if isinstance(k, Mapping):
            if any(v is None for v in k.values()):
                missing.append("intrinsics fx, fy, cx, cy")
            else:
                fx, fy, cx, cy = (number(k[n], f"intrinsics.{n}") for n in ("fx", "fy", "cx", "cy"))
                k = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
        elif k is None:
            missing.append("intrinsics (3x3 K, or fx, fy, cx, cy)")
        if missing:
            raise ValueError(f"calibration lacks {missing}")
        max_depth = d.get("max_depth")
        if max_depth is None and d.get("depth_range") is not None:
            rng = d["depth_range"]
            if not isinstance(rng, list | tuple) or len(rng) != 2:
                raise CalibrationError(f"calibration depth_range must be [min, max] metres; "
                                       f"got {rng!r}")
            max_depth = rng[1]
        convention = {"ros": "opencv", "realsense": "opencv", "mujoco": "opengl"}.get(
            str(d.get("convention", "opencv")).lower(), str(d.get("convention", "opencv")))
        return cls.from_matrices(k, d["camera_to_world"], width, height,
                                 convention=convention,
                                 depth_scale=number(d.get("depth_scale", 1.0), "depth_scale"),
                                 max_depth=None if max_depth is None else number(max_depth,
                                                                                 "max_depth"))

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read a JSON or YAML calibration file (the layout of :meth:`to_dict`)."""
        path = Path(path)
        text = path.read_text()
        data = read_mapping_file(path, text,
                                 fmt="yaml" if path.suffix in (".yaml", ".yml") else "json")
        if not isinstance(data, Mapping):
            raise ValueError(f"{path}: a calibration file holds one mapping; got "
                             f"{type(data).__name__}")
        try:
            return cls.from_dict(data)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None

    def save(self, path: str | Path) -> Path:
        """Write :meth:`to_dict` as JSON, atomically."""
        path = Path(path)
        with atomic_path(path) as tmp:
            Path(tmp).write_text(json.dumps(self.to_dict(), indent=2))
        return path


def as_calibration(value: Any) -> Calibration | PinholeCamera:
    """A :class:`Calibration`, a simulator :class:`PinholeCamera` (used as it is), or a
    dict of :meth:`Calibration.to_dict`'s layout."""
    if isinstance(value, Calibration | PinholeCamera):
        return value
    if isinstance(value, Mapping):
        return Calibration.from_dict(value)
    if isinstance(value, str | Path):
        return Calibration.load(value)
    if callable(getattr(value, "to_dict", None)) and hasattr(value, "camera_to_world"):
        return Calibration.from_dict(value.to_dict())  # a dataset's per-camera calibration
    raise TypeError(f"expected a Calibration, a PinholeCamera, a dict or a calibration file; got "
                    f"{type(value).__name__}")
