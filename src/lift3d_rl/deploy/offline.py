"""Policies trained on an imported recording (``recipes/bc_offline.py``), on the robot.

An offline run's checkpoint carries its recording's setup
(:class:`~lift3d_rl.data.recordings.RecordingSetup`: every camera's calibration and depth units,
the crop box, point count and FPS method, the action layout, the robot-state feature), so
:func:`load_offline_policy` needs neither a simulator nor the dataset. Depth frames go
through the importer's own :class:`~lift3d_rl.data.recordings.CloudBuilder` (each camera's
depth units and range, back-projection, crop, fusion of the cameras, FPS): the cloud a
policy sees on the robot is made exactly as its training clouds were.

Examples:
    >>> policy = load_policy("runs/offline/2026-12-20_18-00-00")  # doctest: +SKIP
    >>> out = policy.act({"depth": {"left": raw_left, "right": raw_right},
    ...                   "robot_state": state})  # doctest: +SKIP
    >>> out.physical["recorded"]  # the action in the recording's columns  # doctest: +SKIP
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.cameras import (
    CalibrationError,
    CameraCalibration,
    CameraRig,
    PinholeCamera,
    as_camera,
)
from lift3d_rl.cameras.io import read_mapping_file
from lift3d_rl.data.recordings import SUITE, CloudBuilder, RecordingSetup
from lift3d_rl.data.recordings.actions import action_stats_from_state_dict, attach_action_stats
from lift3d_rl.data.storage import DatasetError, read_metadata
from lift3d_rl.deploy.actions import recorded_action_meaning
from lift3d_rl.deploy.observation import (
    DEPTH,
    POINT_CLOUD,
    ROBOT_STATE,
    ObservationError,
    depth_array,
    list_shapes,
)
from lift3d_rl.deploy.policy import CalibrationMismatchError, DeployedPolicy
from lift3d_rl.models import make_policy_for_env
from lift3d_rl.models.checks import COLOR_ENCODERS
from lift3d_rl.runs.checkpoint import DEPLOYMENT
from lift3d_rl.runs.config import offline_config_from_dict, without_weight_sources
from lift3d_rl.runs.device import resolve_device
from lift3d_rl.runs.policy import restore_policy

__all__ = ["RecordedPolicy", "is_offline_payload", "load_offline_policy"]


def is_offline_payload(payload: Mapping[str, Any]) -> bool:
    """Whether a checkpoint comes from ``train_offline`` (its config names a ``dataset``)."""
    cfg = payload.get("config")
    return isinstance(cfg, Mapping) and bool(cfg.get("dataset"))


def _key(cal: CameraRig) -> str:
    return json.dumps(cal.to_dict(), sort_keys=True)


class RecordedPolicy(DeployedPolicy):
    """A :class:`DeployedPolicy` of an offline run: clouds made as the importer made them.

    ``act`` takes ``depth`` as ``{camera name: (H, W)}`` in each camera's stored units
    (``value * depth_scale`` = metres; a one-camera run also takes the ``(H, W)`` array),
    or ``point_cloud`` ``(M, 3)`` in the recording's frame; ``robot_state`` as recorded.
    A run on recorded clouds takes ``point_cloud`` in the recorder's units, as the import
    read them: ``value * cloud_scale`` = metres (:attr:`cloud_scale`, the importer's
    ``--cloud-scale``), so the robot sends what its recorder recorded.
    """

    def __init__(self, module: Any, *, setup: RecordingSetup, **kwargs: Any) -> None:
        self.setup = setup
        self._builder: tuple[str, CloudBuilder] | None = None
        self._accepted_keys: list[str] = []
        super().__init__(module, camera=cast(Any, setup.calibration), camera_moves=False,
                         **kwargs)

    @property
    def camera_names(self) -> list[str]:
        cal = self.camera
        return list(cal.names) if isinstance(cal, CameraRig) else []

    @property
    def cloud_scale(self) -> float:
        """Metres per unit of a given ``point_cloud``: the import's ``--cloud-scale`` for a
        recording of clouds (1.0 for clouds made from depth, which are metres)."""
        source = self.setup.source
        if source.get("clouds") != "recorded":
            return 1.0
        return float(source.get("cloud_scale", 1.0))

    @property
    def image_size(self) -> tuple[int, int] | None:
        cal = self.camera
        if not isinstance(cal, CameraRig):
            return None
        first = cal.cameras[0]
        return (first.height, first.width)

    def session(self) -> DeployedPolicy:
        other = cast(RecordedPolicy, super().session())
        other._builder = None  # its own transforms (sessions run on several threads)
        other._accepted_keys = list(self._accepted_keys)
        return other

    def as_camera(self, calibration: Any) -> CameraRig:
        """A rig in the dataset's layout (all cameras), or for a one-camera run one camera
        in any form :func:`~lift3d_rl.cameras.as_camera` reads."""
        try:
            return self._as_rig(calibration)
        except CalibrationError as err:
            raise ValueError(f"bad calibration: {err}") from None

    # -- what the policy expects ----------------------------------------------------------
    def _calibration_metadata(self) -> dict[str, Any] | None:
        cal = self.camera
        return cal.to_dict() if isinstance(cal, CameraRig) else None

    def metadata(self) -> dict[str, Any]:
        meta = super().metadata()
        s, cal = self.setup, self.camera
        obs = meta["observation"]
        if isinstance(cal, CameraRig):
            one = len(cal.cameras) == 1
            obs[DEPTH] = {
                "cameras": {c.name: {"shape": [c.height, c.width],
                                     "depth_scale": c.depth_scale,
                                     "depth_range": c.to_entry()["depth_range"]}
                            for c in cal.cameras},
                "shape": [cal.cameras[0].height, cal.cameras[0].width] if one else None,
                "dtype": "the recording's (uint16 or float)",
                "units": "as recorded: value * depth_scale = metres (z-depth); outside "
                         "depth_range (0, NaN, too far): no reading",
                "give": "{camera name: (H, W)} for every camera, fused as at import"
                        + (" (one camera: the (H, W) array itself)" if one else ""),
                "required": "this or point_cloud",
            }
        else:
            obs[DEPTH] = {"required": False, "note": "the recording holds clouds and no camera "
                          "calibration: give point_cloud (or a calibration with depth)"}
        units = ("m" if self.cloud_scale == 1.0 else
                 f"the recorder's: value * {self.cloud_scale:g} = m (the import's --cloud-scale)")
        obs[POINT_CLOUD]["units"] = (
            f"{units}, the recording's {s.frame} frame; cropped and farthest-point sampled to "
            f"{s.num_points} points as the importer did")
        obs[POINT_CLOUD]["cloud_scale"] = self.cloud_scale
        if ROBOT_STATE in obs:
            obs[ROBOT_STATE]["units"] = self.robot_state_doc
        meta.update({
            "suite": SUITE, "camera": "+".join(self.camera_names) or "recorded",
            "frames": f"clouds, the crop box and positions in the recording's {s.frame!r} "
                      "frame (world: the robot base, as in the calibration's camera_to_world)",
            "crop_box": ({"low": s.crop_low, "high": s.crop_high, "units": f"m, {s.frame} frame"}
                         if s.crop_low is not None else None),
            "recording": {"task": s.task, "frame": s.frame, "dataset": s.dataset,
                          "source": s.source, "state_key": s.state_key,
                          "num_points": s.num_points, "fps_method": s.fps_method,
                          "workspace": {"low": s.workspace_low, "high": s.workspace_high}},
        })
        return meta

    # -- observation ------------------------------------------------------------------------
    def _parse(self, observation: Mapping[str, Any]) -> dict[str, Any]:
        if not isinstance(observation, Mapping) or observation.get(DEPTH) is None:
            return super()._parse(observation)
        frames = self._depth_frames(observation[DEPTH])
        first = next(iter(frames.values()))
        out = super()._parse({**observation, DEPTH: first})
        lead = first.shape[:-2]
        for name, arr in frames.items():
            if arr.ndim != first.ndim or arr.shape[:-2] != lead:
                raise ObservationError(f"depth of camera {name!r} has shape {arr.shape}; the "
                                       f"cameras disagree on the batch (first: {first.shape})")
        out[DEPTH] = frames
        return out

    def _depth_frames(self, depth: Any) -> dict[str, np.ndarray]:
        names = self.camera_names
        if not names:
            raise ObservationError(
                f"{self.setup.task} was recorded as point clouds without a camera "
                "calibration: give point_cloud (M, 3), or pass calibration=... for depth")
        if not isinstance(depth, Mapping):
            if len(names) > 1:
                got = (f"a list of {len(depth)} arrays of shapes {list_shapes(depth)}"
                       if isinstance(depth, list | tuple) else f"shape {np.shape(depth)}")
                cal = self.setup.calibration
                sizes = ", ".join(f"{c.name} {c.height}x{c.width}"
                                  for c in (cal.cameras if cal is not None else ()))
                raise ObservationError(
                    f"this run fuses the cameras {names} ({sizes}, H x W): give "
                    f"depth={{name: (H, W) array}} for each of them; got {got}")
            depth = {names[0]: depth}
        unknown = sorted(set(depth) - set(names))
        missing = [n for n in names if n not in depth]
        if unknown or missing:
            raise ObservationError(f"depth is given for cameras {sorted(depth)}; the run "
                                   f"fuses {names}" + (f" (missing {missing})" if missing else "")
                                   + (f" (unknown {unknown})" if unknown else ""))
        out = {}
        for n in names:
            arr = depth_array(depth[n], f"depth of camera {n!r}")
            if arr.ndim not in (2, 3):
                raise ObservationError(f"depth of camera {n!r} must be an (H, W) array (or "
                                       f"B x (H, W)); got {arr.dtype} of shape {arr.shape}")
            out[n] = arr
        return out

    def _as_rig(self, value: Any) -> CameraRig:
        """A rig in the dataset's layout (all cameras), or for a one-camera run one camera
        in any form :func:`~lift3d_rl.cameras.as_camera` reads."""
        run = self.run_camera
        if isinstance(value, CameraRig):
            return self._in_run_order(value)
        if isinstance(value, str | Path):  # the one reader of calibration files
            path = Path(value)
            value = read_mapping_file(path, path.read_text())
        if isinstance(value, Mapping) and ("cameras" in value or "image_size" in value):
            return self._in_run_order(CameraRig.from_dict(value, source="the given calibration"))
        names = self.camera_names
        if isinstance(value, CameraCalibration) and value.name in names:
            one = value  # a camera of the rig, by its name
        else:
            if len(names) != 1 or not isinstance(run, CameraRig):
                raise ValueError(
                    f"this run fuses the cameras {names}: give a calibration of all of them "
                    "(the dataset's layout: version, frame, cameras: {name: ...}; see "
                    "policy.metadata()['calibration'])")
            cam = as_camera(value)
            if isinstance(cam, PinholeCamera):
                cam = CameraCalibration.from_pinhole(cam, depth_scale=1.0)
            rec = run.cameras[0]  # its name; the near limit and (unless given) the far one
            far = cam.depth_range[1] if np.isfinite(cam.depth_range[1]) else rec.depth_range[1]
            one = cam.replace(name=names[0], depth_range=(rec.depth_range[0], far))
        frame = run.frame if isinstance(run, CameraRig) else "world"
        return CameraRig((one,), frame=frame, source="the given calibration")

    def _in_run_order(self, cal: CameraRig) -> CameraRig:
        """The cameras in the run's order (the order their points were fused in)."""
        names = self.camera_names
        if sorted(cal.names) != sorted(names) or cal.names == names:
            return cal  # another set of cameras: _check names it
        return CameraRig(tuple(cal[n] for n in names), frame=cal.frame, source=cal.source)

    def _camera(self, calibration: Any, accept: bool | None,
                obs: Mapping[str, Any]) -> tuple[Any, float]:
        if DEPTH not in obs:
            return None, 1.0
        accept = self.accept_calibration if accept is None else accept
        if calibration is None:
            return self.camera, 1.0
        try:
            cal = self._as_rig(calibration)
        except (TypeError, ValueError, OSError) as err:
            raise ObservationError(f"bad calibration: {err}") from None
        self._check(cal, accept)
        return cal, 1.0

    def _check(self, cam: Any, accept: bool) -> None:
        """Refuse another set of cameras always, and a moved or different camera unless
        accepted (a fixed calibration is checked once)."""
        run = self.run_camera
        if not isinstance(run, CameraRig):
            return
        if not isinstance(cam, CameraRig):
            cam = self._as_rig(cam)
        if sorted(cam.names) != sorted(run.names) or cam.frame != run.frame:
            raise ObservationError(
                f"the calibration lists cameras {cam.names} in frame {cam.frame!r}; the run was "
                f"trained on {run.names} in frame {run.frame!r} (a policy needs the cameras "
                "it was trained with, fused the same way)")
        key = _key(cam)
        if accept or key in self._accepted_keys:
            return
        diffs = []
        for mine in cam.cameras:
            theirs = run[mine.name]
            d = mine.differences(theirs)
            if run.frame == "camera":  # clouds in the camera's own frame: its pose is unused
                d = [x for x in d if not x.startswith("camera ")]
            diffs += [f"{mine.name}: {x}" for x in d]
        if diffs:
            raise CalibrationMismatchError(
                "the calibration differs from the cameras the policy was trained with ("
                + "; ".join(diffs) + "). A policy sees a moved or different camera as a "
                "different scene; to run it anyway pass accept_calibration=True (the server: "
                "--accept-calibration, or accept_calibration in the act request)")
        self._accepted_keys = [*self._accepted_keys[-7:], key]

    def _builder_for(self, cal: CameraRig) -> CloudBuilder:
        key = _key(cal)
        if self._builder is None or self._builder[0] != key:
            self._builder = (key, self.setup.cloud_builder(cal))
        return self._builder[1]

    def _one(self, obs: Mapping[str, Any], i: int, camera: Any, scale: float) -> TensorDict:
        """Element ``i``'s cloud as the importer made it (depth) or sampled it (clouds)."""
        batched = bool(obs["batch"])
        box = f"the run's crop box {self.setup.crop_low}..{self.setup.crop_high} (m)"
        hint = (f"Check the depth units (each camera's depth_scale), the camera_to_world "
                f"poses and {box}" if DEPTH in obs else
                f"Check the cloud's units (this run takes value * {self.cloud_scale:g} = "
                f"metres, as its import's --cloud-scale), its frame ({self.setup.frame!r}) "
                f"and {box}")
        try:
            if DEPTH in obs:
                cal = cast(CameraRig, camera)
                raw = []
                for c in cal.cameras:
                    d = obs[DEPTH][c.name]
                    d = d[i] if batched else d
                    if tuple(d.shape) != (c.height, c.width):
                        raise ObservationError(
                            f"the depth image of camera {c.name!r} is {d.shape[0]}x{d.shape[1]} "
                            f"(H x W) but its calibration is for {c.height}x{c.width}; pass the "
                            "calibration of this camera at this resolution, or resize the image")
                    raw.append(d)
                builder = self._builder_for(cal)
                cloud, n = builder(builder.to_metres(raw))
                count = torch.tensor([n])
            else:
                pts = np.array(obs[POINT_CLOUD][i] if batched else obs[POINT_CLOUD],
                               dtype=np.float32)
                if self.cloud_scale != 1.0:  # the recorder's units, scaled as at import
                    pts[..., :3] *= np.float32(self.cloud_scale)
                cloud, count = self.setup.sample_points(pts)
        except (ValueError, RuntimeError) as err:
            if isinstance(err, ObservationError):
                raise
            raise ObservationError(f"{err}. {hint}") from None
        td = TensorDict({keys.POINT_CLOUD: cloud.float(),
                         keys.NUM_VALID_POINTS: count.reshape(1).long()}, [])
        if self.specs.robot_state_shape is not None:
            state = obs[ROBOT_STATE][i] if batched else obs[ROBOT_STATE]
            td.set(keys.ROBOT_STATE, torch.from_numpy(
                np.require(state, dtype=np.float32, requirements=["C", "W"])))
        return td


# an imported dataset is the only copy of the recording's conversion: never advise deleting it
_REIMPORT = ("import its recording again with this lift3d_rl (python -m "
             "lift3d_rl.data.lerobot.recordings or import_zarr) to a new --out, or over it with "
             "--overwrite")


def _setup_of(payload: Mapping[str, Any], dataset: str, ckpt: Path) -> RecordingSetup:
    record = payload.get(DEPLOYMENT)
    if record is not None:
        return RecordingSetup.from_dict(dict(record))
    try:  # an offline checkpoint of an earlier release: read the dataset's metadata
        meta = read_metadata(dataset, what="imported dataset", redo=_REIMPORT)
    except (DatasetError, OSError) as err:
        raise FileNotFoundError(
            f"{ckpt} predates recording setups in checkpoints and its dataset {dataset} "
            f"cannot be read ({type(err).__name__}: {err}); restore the dataset at that path "
            "to load it (or retrain the run with this lift3d_rl)") from None
    return RecordingSetup.from_meta(meta, dataset)


def load_offline_policy(ckpt: Path, payload: Mapping[str, Any], *,
                        device: str | torch.device = "cpu", calibration: Any = None,
                        accept_calibration: bool = False, seed: int | None = None,
                        torch_threads: int | None = None) -> RecordedPolicy:
    """The policy of an offline run's verified checkpoint ``payload`` (see :func:`load_policy`).

    The policy is built from the recorded specs (no env), its camera is the recorded
    calibration (or ``calibration``, checked against it), and its actions' meaning comes
    from the recorded layout and the checkpoint's action stats.
    """
    cfg = offline_config_from_dict(dict(payload["config"]))
    if cfg.policy.encoder.use_color and cfg.policy.encoder.name in COLOR_ENCODERS:
        raise ValueError(f"{ckpt}: this run reads per-point colour (policy.encoder.use_color="
                         "true), which deployment does not take yet (observations carry xyz "
                         "clouds or depth); train with policy.encoder.use_color=false to "
                         "deploy")
    cfg = without_weight_sources(cfg)
    setup = _setup_of(payload, str(cfg.dataset), ckpt)
    specs = setup.env_specs()
    dev = resolve_device(str(device))
    module = make_policy_for_env(cfg.policy, cfg.env, specs)
    stats = action_stats_from_state_dict(payload["model"])
    if stats is not None:  # trained on normalised actions: the stats live on the policy
        attach_action_stats(module, setup.stats)
    module = restore_policy(module, payload["model"], dev, seed)
    offset, scale = (stats if stats is not None else
                     (torch.zeros(specs.action_dim), torch.ones(specs.action_dim)))
    meaning = recorded_action_meaning(setup.layout, setup.action_names, offset, scale,
                                      setup.frame)
    state = (f"{specs.state_dim} values as recorded"
             + (f" in the dataset's {setup.state_key!r} feature" if setup.state_key else "")
             + " (the recording's order and units)")
    policy = RecordedPolicy(
        module, setup=setup, config=cfg, env_cfg=cfg.env, specs=specs, checkpoint=ckpt,
        actions=meaning, robot_state_doc=state, device=dev, torch_threads=torch_threads,
        accept_calibration=accept_calibration)
    if calibration is not None:
        policy.use_calibration(calibration, accept_calibration)
    return policy
