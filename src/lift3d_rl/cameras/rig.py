"""A rig: the cameras of one scene, the frame their clouds are fused in, and its file.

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

Each entry is one :class:`~lift3d_rl.cameras.calibration.CameraCalibration` (its rig
layout, :meth:`~lift3d_rl.cameras.calibration.CameraCalibration.to_entry`). Reading a file
checks what the numbers alone decide (:mod:`lift3d_rl.cameras.checks`): a principal point
inside the image, focal lengths that give a field of view of 10 to 170 degrees, a proper
rotation in ``camera_to_world`` (a reflection or a scaled matrix is named), each camera and
depth ``key`` once (also against duplicate keys in the YAML/JSON text). On import,
:meth:`CameraRig.scene_warnings` adds heuristic warnings: a camera that does not look at
the crop box (with the inverse named when it would: a world-to-camera matrix), a camera
more than 10 m away (millimetres), and cameras that disagree on the height of the table
they see.

Examples:
    >>> from lift3d_rl.cameras.calibration import CameraCalibration
    >>> rig = CameraRig((CameraCalibration(name="front", height=2, width=2, fx=1.0, fy=1.0,
    ...                                    cx=0.5, cy=0.5),))
    >>> rig.names, rig.to_dict()["cameras"]["front"]["image_size"]
    (['front'], [2, 2])
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lift3d_rl.cameras.calibration import CameraCalibration
from lift3d_rl.cameras.checks import CalibrationError, cross_camera_warnings, distance_warning
from lift3d_rl.cameras.conventions import FRAMES
from lift3d_rl.cameras.io import read_mapping_file, write_mapping_file
from lift3d_rl.cameras.pinhole import CalibratedCamera, backproject

__all__ = ["VERSION", "CameraRig"]

VERSION = 1
"""The rig file format this library reads and writes."""


@dataclass(frozen=True)
class CameraRig:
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
                (:func:`~lift3d_rl.cameras.checks.cross_camera_warnings`).
            box_low: crop box (world frame): every camera must look at it.
            box_high: crop box corner.
        """
        if self.frame != "world":
            return []
        out = []
        if box_low is not None and box_high is not None:
            for c in self.cameras:
                out += [f"camera {c.name!r}: {w}" for w in c.pose_warnings(box_low, box_high)]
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
                "cameras": {c.name: c.to_entry() for c in self.cameras}}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, source: str = "<dict>") -> CameraRig:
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
        return cls(tuple(CameraCalibration.from_dict(c, name=str(n), source=source,
                                                     require_pose=False)
                         for n, c in cams.items()),
                   frame=str(d.get("frame", "world")), source=source)

    @classmethod
    def load(cls, path: str | os.PathLike, *, dataset: str | os.PathLike | None = None
             ) -> CameraRig:
        """Read a rig file (``.yaml``/``.yml``/``.json``).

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
                "intrinsics, camera_to_world and depth_scale: write them to a YAML file "
                "(format: lift3d_rl.cameras.rig; docs/real-robots.md, 'Calibration') and "
                "pass it with --calibration")
        try:
            data = read_mapping_file(path, path.read_text())
        except ValueError as err:  # invalid JSON/YAML, or a key given twice
            raise CalibrationError(str(err)) from None
        return cls.from_dict(data, source=str(path))

    def save(self, path: str | os.PathLike) -> Path:
        """Write the rig as YAML (or JSON for a ``.json`` path), atomically."""
        return write_mapping_file(self.to_dict(), path)
