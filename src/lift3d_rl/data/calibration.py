"""Camera calibration files of real recordings: intrinsics, extrinsics, depth units.

A recording from a real robot needs, for each camera, what the simulator knows for free:
the pinhole intrinsics, the camera-to-world (robot base) pose and the units of its depth
images. LeRobot datasets have no standard field for them (and DP3 zarr buffers hold
clouds already), so they come from a small YAML or JSON file next to the dataset::

    # calibration.yaml
    version: 1
    frame: world              # "world" (robot base; needs camera_to_world) | "camera"
    cameras:
      front:                  # any name; `key` says which dataset feature holds its depth
        key: observation.images.depth
        rgb_key: observation.images.rgb      # optional, aligned with the depth
        image_size: [480, 640]              # [height, width] of the stored frames
        intrinsics: {fx: 605.1, fy: 604.8, cx: 321.2, cy: 240.7}   # pixels
        convention: opencv    # camera axes: opencv (+z forward, +y down, x right,
                              # RealSense, OpenCV, ROS optical frames) | opengl/mujoco
                              # (-z forward, +y up)
        camera_to_world:      # 4x4 row-major, metres; maps camera coordinates to world
          - [1, 0, 0, 0.5]
          - [0, -1, 0, 0.0]
          - [0, 0, -1, 1.2]
          - [0, 0, 0, 1]
        depth_scale: 0.001    # metres per stored unit (RealSense D4xx: 0.001, L515: 0.00025)
        depth_range: [0.1, 3.0]   # metres; readings outside (and 0 = no reading) are dropped

Pixel coordinates follow OpenCV: pixel ``(u, v)`` (column, row) has its centre at
``(u, v)``, so a centred principal point is ``cx = (W - 1) / 2``.

Reading a file checks what the numbers alone decide (:mod:`lift3d_rl.data.calibration_checks`,
shared with the deployment reader): a principal point inside the image, focal lengths
that give a field of view of 10 to 170 degrees, a proper rotation in ``camera_to_world``
(a reflection or a scaled matrix is named), each camera and depth ``key`` once (also
against duplicate keys in the YAML/JSON text). On import,
:meth:`Calibration.scene_warnings` adds heuristic warnings: a camera that does not look
at the crop box (with the inverse named when it would: a world-to-camera matrix), a
camera more than 10 m away (millimetres), and cameras that disagree on the height of the
table they see.

:meth:`CameraCalibration.camera` turns one entry into a :class:`CalibratedCamera`, a
:class:`~lift3d_rl.envs.cameras.PinholeCamera` that
:class:`~lift3d_rl.envs.transforms.DepthToPointCloud` back-projects exactly like a
simulator camera (same code path, crop box and far-plane handling).
:func:`calibration_from_pinhole` goes the other way (a simulator camera written as a
real one; the round-trip tests export MetaWorld episodes that way).

Examples:
    >>> cal = CameraCalibration(name="front", height=2, width=2, fx=1.0, fy=1.0, cx=0.5,
    ...                         cy=0.5, camera_to_world=np.eye(4))
    >>> cal.camera().rays_world().shape
    (3, 4)
"""

from __future__ import annotations

import functools
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lift3d_rl.atomic import write_text_atomic
from lift3d_rl.data.calibration_checks import (
    cross_camera_warnings,
    distance_warning,
    image_size_from,
    intrinsics_from_fields,
    intrinsics_problems,
    matrix_field,
    number,
    pose_warnings,
    read_mapping_file,
    rotation_problem,
)
from lift3d_rl.envs.cameras import PinholeCamera
from lift3d_rl.envs.transforms import backproject

__all__ = [
    "CONVENTIONS",
    "FRAMES",
    "CalibratedCamera",
    "CalibrationError",
    "CameraCalibration",
    "Calibration",
    "calibration_from_pinhole",
    "check_depth_units",
    "load_calibration",
    "save_calibration",
]

CONVENTIONS = ("opencv", "opengl")
"""Camera-axis conventions: OpenCV (+z forward, +y down) and OpenGL/MuJoCo (-z, +y up)."""
_CONVENTION_ALIASES = {"opencv": "opencv", "ros": "opencv", "realsense": "opencv",
                       "opengl": "opengl", "mujoco": "opengl", "blender": "opengl"}
FRAMES = ("world", "camera")
"""``world``: clouds in the robot base frame via ``camera_to_world``; ``camera``: in the
(first) camera's OpenCV frame, for users without extrinsics."""
VERSION = 1
_FLIP_YZ = np.diag([1.0, -1.0, -1.0])
# Depth medians (metres) outside this range are not a tabletop scene seen by a depth camera:
# almost always the wrong depth_scale (millimetres read as metres, or the reverse).
PLAUSIBLE_DEPTH_M = (0.03, 15.0)


class CalibrationError(ValueError):
    """A calibration file is missing, malformed, or does not fit the recorded frames."""


@dataclass(frozen=True)
class CalibratedCamera(PinholeCamera):
    """A pinhole camera with measured intrinsics ``fx, fy, cx, cy`` (OpenCV pixel centres).

    ``rotation`` is camera-to-world in MuJoCo/OpenGL axes, as for every
    :class:`PinholeCamera`. Images are used as recorded: unlike a simulator camera, an
    upside-down mount is not rotated upright (the calibration describes the stored image).
    """

    fx: float = 1.0
    fy: float = 1.0
    cx: float = 0.0
    cy: float = 0.0

    @property
    def upside_down(self) -> bool:
        return False

    @property
    def focal(self) -> float:
        return self.fy

    def effective_rotation(self) -> np.ndarray:
        return np.asarray(self.rotation, dtype=np.float32)

    def rays_world(self) -> np.ndarray:
        return _calibrated_rays(self.height, self.width, self.fx, self.fy, self.cx, self.cy,
                                self.effective_rotation().tobytes())


@functools.lru_cache(maxsize=16)
def _calibrated_rays(height: int, width: int, fx: float, fy: float, cx: float, cy: float,
                     rot_bytes: bytes) -> np.ndarray:
    """``(3, H * W)`` world rays with camera-frame z component -1 (OpenGL axes).

    For MuJoCo intrinsics (``fx = fy = f``, ``cx = W / 2 - 0.5``) every step is the same
    float arithmetic as :func:`lift3d_rl.envs.cameras.pixel_rays`, so the rays are equal bit
    for bit (what lets a deployed policy reproduce collector evaluation exactly).
    """
    u = (np.arange(width, dtype=np.float64) - cx) / fx
    v = (np.arange(height, dtype=np.float64) - cy) / fy
    uu, vv = np.meshgrid(u, v)
    rays = np.stack([uu, -vv, -np.ones_like(uu)], axis=-1).reshape(-1, 3).astype(np.float32)
    rot = np.frombuffer(rot_bytes, dtype=np.float32).reshape(3, 3)
    out = np.ascontiguousarray((rays @ rot.T).T)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class CameraCalibration:
    """One camera of a calibration file (see the module docstring for the fields).

    ``camera_to_world`` is stored as given, in ``convention`` axes; :meth:`camera` converts.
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
    depth_scale: float = 0.001
    depth_range: tuple[float, float] = (0.0, math.inf)
    key: str | None = None
    rgb_key: str | None = None

    def __post_init__(self) -> None:
        m = np.asarray(self.camera_to_world, dtype=np.float64)
        if m.shape == (3, 4):
            m = np.vstack([m, [0, 0, 0, 1]])
        if m.shape != (4, 4) or not np.isfinite(m).all():
            raise CalibrationError(f"camera {self.name!r}: camera_to_world must be a finite 4x4 "
                                   f"(or 3x4) matrix; got shape {m.shape}")
        if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-6):
            raise CalibrationError(f"camera {self.name!r}: the last row of camera_to_world "
                                   f"must be [0, 0, 0, 1]; got {m[3].tolist()} (a transposed "
                                   "matrix? give it row by row)")
        if (why := rotation_problem(m[:3, :3])) is not None:
            raise CalibrationError(f"camera {self.name!r}: {why}")
        object.__setattr__(self, "camera_to_world", m)
        conv = _CONVENTION_ALIASES.get(str(self.convention).lower())
        if conv is None:
            raise CalibrationError(f"camera {self.name!r}: unknown convention "
                                   f"{self.convention!r}; expected one of {list(CONVENTIONS)}")
        object.__setattr__(self, "convention", conv)
        if min(self.height, self.width) < 1:
            raise CalibrationError(f"camera {self.name!r}: image_size must be positive")
        if not (self.fx > 0 and self.fy > 0 and math.isfinite(self.cx + self.cy)):
            raise CalibrationError(f"camera {self.name!r}: intrinsics need fx, fy > 0 and "
                                   "finite cx, cy (pixels)")
        problems = intrinsics_problems(self.height, self.width, self.fx, self.fy, self.cx,
                                       self.cy)
        if problems:
            raise CalibrationError(f"camera {self.name!r}: " + "; ".join(problems))
        if not self.depth_scale > 0:
            raise CalibrationError(f"camera {self.name!r}: depth_scale must be > 0 (metres per "
                                   "stored depth unit, e.g. 0.001 for millimetres)")
        lo, hi = (float(v) for v in self.depth_range)
        if not 0 <= lo < hi:
            raise CalibrationError(f"camera {self.name!r}: depth_range must be [min, max] "
                                   f"metres with 0 <= min < max; got {self.depth_range}")
        object.__setattr__(self, "depth_range", (lo, hi))

    # -- geometry ---------------------------------------------------------------------
    @property
    def rotation_opengl(self) -> np.ndarray:
        """``(3, 3)`` camera-to-world rotation in OpenGL/MuJoCo camera axes."""
        rot = self.camera_to_world[:3, :3]
        return rot @ _FLIP_YZ if self.convention == "opencv" else rot

    @property
    def rotation_opencv(self) -> np.ndarray:
        """``(3, 3)`` camera-to-world rotation in OpenCV camera axes."""
        rot = self.camera_to_world[:3, :3]
        return rot if self.convention == "opencv" else rot @ _FLIP_YZ

    def camera(self, *, frame: str = "world") -> CalibratedCamera:
        """The :class:`CalibratedCamera` to back-project this camera's depth.

        Args:
            frame: ``"world"`` (the calibrated pose) or ``"camera"`` (identity pose in
                OpenCV axes: clouds in this camera's own optical frame).
        """
        if frame not in FRAMES:
            raise CalibrationError(f"unknown frame {frame!r}; expected one of {list(FRAMES)}")
        if frame == "camera":
            pos, rot = np.zeros(3), _FLIP_YZ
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
        return _replace(self, height=int(height), width=int(width), fx=self.fx * sx,
                        fy=self.fy * sy, cx=(self.cx + 0.5) * sx - 0.5,
                        cy=(self.cy + 0.5) * sy - 0.5)

    def to_metres(self, raw: np.ndarray) -> np.ndarray:
        """Stored depth values -> float32 metres, out-of-range readings set to 0."""
        d = np.asarray(raw).astype(np.float32) * np.float32(self.depth_scale)
        lo, hi = self.depth_range
        d[~np.isfinite(d) | (d < lo) | (d > hi)] = 0.0
        return d

    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view, degrees."""
        return (math.degrees(2 * math.atan(self.width / (2 * self.fx))),
                math.degrees(2 * math.atan(self.height / (2 * self.fy))))

    def pose_warnings(self, box_low: Sequence[float], box_high: Sequence[float]) -> list[str]:
        """Heuristic: does this camera look at the crop box? (see
        :func:`~lift3d_rl.data.calibration_checks.pose_warnings`); when the inverse of
        ``camera_to_world`` would, the message says to invert it."""
        def found(cal: CameraCalibration) -> list[str]:
            return pose_warnings(cal.camera_to_world[:3, 3], cal.rotation_opencv[:, 2],
                                 cal.fov_deg(), box_low, box_high)

        problems = found(self)
        if not problems:
            return []
        inverse = _replace(self, camera_to_world=np.linalg.inv(self.camera_to_world))
        hint = ("its inverse would place the camera at "
                f"{np.round(inverse.camera_to_world[:3, 3], 3).tolist()} looking at the box: "
                "camera_to_world is probably world-to-camera; invert it"
                if not found(inverse) else
                "check camera_to_world (world-to-camera given? relative to another frame? "
                "millimetres?) and the crop box")
        return [f"camera {self.name!r}: " + "; ".join(problems) + f"; {hint}"]

    # -- (de)serialisation ------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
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
    def from_dict(cls, name: str, d: Mapping[str, Any], *, source: str = "<dict>"
                  ) -> CameraCalibration:
        """Parse one camera entry; errors name ``source`` and the field to fix."""
        where = f"{source}: camera {name!r}"
        if not isinstance(d, Mapping):
            raise CalibrationError(f"{where} must be a mapping of fields")
        known = {"image_size", "intrinsics", "convention", "camera_to_world", "depth_scale",
                 "depth_range", "key", "rgb_key", "K"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise CalibrationError(f"{where}: unknown fields {unknown}; expected {sorted(known)}")
        for req in ("image_size", "depth_scale"):
            if req not in d:
                raise CalibrationError(f"{where} has no {req!r}; add it (see the calibration "
                                       "format in lift3d_rl.data.calibration)")
        try:
            fx, fy, cx, cy = intrinsics_from_fields(d)
            height, width = image_size_from(d["image_size"])
            rng = d.get("depth_range", [0.0, None])
            if not isinstance(rng, Sequence) or isinstance(rng, str) or len(rng) != 2:
                raise ValueError(f"depth_range must be [min, max] metres; got {rng!r}")
            rng = (number(rng[0] or 0.0, "depth_range[0]"),
                   math.inf if rng[1] is None else number(rng[1], "depth_range[1]"))
            c2w = matrix_field(d.get("camera_to_world", np.eye(4)), "camera_to_world",
                                ((4, 4), (3, 4)))
            for k in ("key", "rgb_key"):
                if d.get(k) is not None and not isinstance(d[k], str):
                    raise ValueError(f"{k} must be a dataset feature name (a string); got "
                                     f"{d[k]!r}")
            return cls(name=name, height=height, width=width, fx=fx, fy=fy, cx=cx, cy=cy,
                       camera_to_world=c2w, convention=d.get("convention", "opencv"),
                       depth_scale=number(d["depth_scale"], "depth_scale"), depth_range=rng,
                       key=d.get("key"), rgb_key=d.get("rgb_key"))
        except CalibrationError as err:
            raise CalibrationError(f"{source}: {err}") from None
        except ValueError as err:
            raise CalibrationError(f"{where}: {err}") from None


def _replace(cal: CameraCalibration, **kw: Any) -> CameraCalibration:
    import dataclasses

    return dataclasses.replace(cal, **kw)


@dataclass(frozen=True)
class Calibration:
    """Every camera of one dataset, and the frame clouds are expressed in.

    Attributes:
        cameras: in file order (the first is the reference of ``frame="camera"``).
        frame: ``"world"`` or ``"camera"``.
        source: where it was read from (for messages).
    """

    cameras: tuple[CameraCalibration, ...]
    frame: str = "world"
    source: str = "<memory>"

    def __post_init__(self) -> None:
        if not self.cameras:
            raise CalibrationError(f"{self.source} lists no cameras")
        if self.frame not in FRAMES:
            raise CalibrationError(f"{self.source}: frame must be one of {list(FRAMES)}; got "
                                   f"{self.frame!r}")
        names = [c.name for c in self.cameras]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise CalibrationError(f"{self.source}: cameras {twice} are listed more than once; "
                                   "give each camera one entry under a unique name")
        keys = [(c.name, c.key) for c in self.cameras if c.key is not None]
        for key in sorted({k for _, k in keys}):
            readers = [n for n, k in keys if k == key]
            if len(readers) > 1:
                raise CalibrationError(
                    f"{self.source}: cameras {readers} all read depth from key {key!r}: each "
                    "camera's `key` must name its own depth feature (one camera recorded "
                    "twice would fuse one image with two poses)")
        if self.frame == "camera" and len(self.cameras) > 1:
            raise CalibrationError(
                f"{self.source}: frame 'camera' expresses clouds in one camera's frame, but "
                f"{len(self.cameras)} cameras are listed: fusing cameras needs their "
                "camera_to_world (frame: world)")

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def __getitem__(self, name: str) -> CameraCalibration:
        for c in self.cameras:
            if c.name == name:
                return c
        raise CalibrationError(f"{self.source} has no camera {name!r}; cameras: {self.names}")

    def scene_warnings(self, depth_m: Sequence[np.ndarray] | None = None, *,
                       box_low: Sequence[float] | None = None,
                       box_high: Sequence[float] | None = None) -> list[str]:
        """Heuristic doubts about the cameras' poses, in words naming this file.

        Args:
            depth_m: one ``(H, W)`` metric depth frame per camera (calibration order): with
                two or more cameras, their tables must agree in height
                (:func:`~lift3d_rl.data.calibration_checks.cross_camera_warnings`).
            box_low: crop box (world frame): every camera must look at it.
            box_high: crop box corner.
        """
        if self.frame != "world":
            return []
        out = []
        if box_low is not None and box_high is not None:
            for c in self.cameras:
                out += c.pose_warnings(box_low, box_high)
        else:  # no box: only the distance from the robot base (the world origin)
            for c in self.cameras:
                far = distance_warning(c.camera_to_world[:3, 3], [0.0, 0.0, 0.0],
                                       "the world origin (robot base)")
                out += [] if far is None else [f"camera {c.name!r}: {far}"]
        if depth_m is not None and len(self.cameras) > 1:
            clouds = {c.name: backproject(np.asarray(d, np.float32), c.camera(), far_fraction=1.0)
                      for c, d in zip(self.cameras, depth_m, strict=True)}
            out += cross_camera_warnings(clouds, box_low=box_low, box_high=box_high)
        return [f"{self.source}: {w}" for w in out]

    def pinholes(self) -> list[CalibratedCamera]:
        """One :class:`CalibratedCamera` per camera, in :attr:`frame`."""
        return [c.camera(frame=self.frame) for c in self.cameras]

    def to_dict(self) -> dict[str, Any]:
        return {"version": VERSION, "frame": self.frame,
                "cameras": {c.name: c.to_dict() for c in self.cameras}}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, source: str = "<dict>") -> Calibration:
        if not isinstance(d, Mapping):
            raise CalibrationError(f"{source} must hold a mapping (version, frame, cameras)")
        version = d.get("version", VERSION)
        if version != VERSION:
            raise CalibrationError(f"{source} has calibration version {version!r}; this "
                                   f"library reads version {VERSION}")
        cams = d.get("cameras")
        if cams is None:  # one camera, its fields at the top level
            body = {k: v for k, v in d.items() if k not in ("version", "frame", "name")}
            cams = {str(d.get("name", "camera")): body}
        if not isinstance(cams, Mapping) or not cams:
            raise CalibrationError(f"{source}: 'cameras' must map camera names to entries")
        return cls(tuple(CameraCalibration.from_dict(str(n), c, source=source)
                         for n, c in cams.items()),
                   frame=str(d.get("frame", "world")), source=source)


def load_calibration(path: str | os.PathLike, *, dataset: str | os.PathLike | None = None
                     ) -> Calibration:
    """Read a calibration file (``.yaml``/``.yml``/``.json``).

    Args:
        path: the file.
        dataset: the dataset it is for (named in the message when the file is missing).

    Raises:
        CalibrationError: missing, unreadable, or malformed (the message names the field).
    """
    path = Path(path)
    if not path.is_file():
        for_what = f" for {dataset}" if dataset is not None else ""
        raise CalibrationError(
            f"no calibration file at {path}{for_what}. Real depth needs each camera's "
            "intrinsics, camera_to_world and depth_scale: write them to a YAML file (format: "
            "lift3d_rl.data.calibration; docs/real-robots.md, 'Calibration') and pass it "
            "with --calibration")
    text = path.read_text()
    try:
        data = read_mapping_file(path, text)
    except ValueError as err:  # invalid JSON/YAML, or a key given twice
        raise CalibrationError(str(err)) from None
    return Calibration.from_dict(data, source=str(path))


def save_calibration(calibration: Calibration, path: str | os.PathLike) -> Path:
    """Write ``calibration`` as YAML (or JSON for a ``.json`` path), atomically."""
    path = Path(path)
    data = calibration.to_dict()
    if path.suffix.lower() == ".json":
        text = json.dumps(data, indent=2) + "\n"
    else:
        import yaml

        text = yaml.safe_dump(data, sort_keys=False)
    write_text_atomic(text, path)
    return path


def calibration_from_pinhole(camera: PinholeCamera, name: str, *, depth_scale: float = 0.001,
                             depth_range: Sequence[float] = (0.0, math.inf),
                             key: str | None = None) -> CameraCalibration:
    """A simulator camera written the way a real one is calibrated (OpenCV axes).

    The pose is that of the *stored* (upright) image, so a MuJoCo camera mounted upside
    down gets the rolled rotation its upright frames were taken with.
    """
    rot_cv = camera.effective_rotation().astype(np.float64) @ _FLIP_YZ
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot_cv, camera.position
    f = camera.focal
    return CameraCalibration(name=name, height=camera.height, width=camera.width, fx=f, fy=f,
                             cx=(camera.width - 1) / 2.0, cy=(camera.height - 1) / 2.0,
                             camera_to_world=m, convention="opencv", depth_scale=depth_scale,
                             depth_range=(float(depth_range[0]), float(depth_range[1])), key=key)


def check_depth_units(raw: np.ndarray, cal: CameraCalibration, *, source: str,
                      calibration_file: str | None = None) -> None:
    """Raise when stored depth values do not fit the stated units or image size.

    Args:
        raw: ``(..., H, W)`` depth values as stored (before ``depth_scale``).
        cal: the camera's calibration.
        source: the file the frames came from (named in the message).
        calibration_file: the calibration file (named in the message).

    Raises:
        CalibrationError: frames of another size than ``image_size``, no valid reading at
            all, or a median depth outside :data:`PLAUSIBLE_DEPTH_M` (names the
            depth_scale that would fit).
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
