"""A trained policy with its run's observation pipeline: ``policy.act(observation)``.

:func:`~lift3d_rl.deploy.load.load_policy` rebuilds the checkpoint's policy the way
checkpoint evaluation does (the config upgraded to today's layout, the digest verified, no
weight downloaded) and wraps it with everything the run trained with: crop box, point
count, camera, action bounds and meaning, DP3's observation history and action chunking.
:meth:`DeployedPolicy.act` then takes what a robot has, a depth image (or a point cloud),
optional RGB, the robot state and optionally the camera calibration, and returns the
action.

Exactness: the observation goes through the env stack's own transforms
(:class:`~lift3d_rl.envs.transforms.DepthToPointCloud` with the crop box, then
:class:`~lift3d_rl.envs.transforms.FarthestPointSample`, per robot as in each env worker),
then through an :class:`~lift3d_rl.deploy.feed.ObservationFeed` env carrying the
transforms the policy asks for (``policy.env_transforms()``), driven the way a collector
drives an env (``reset``, then ``step_and_maybe_reset``). Fed the simulator's depth frames
and cameras, ``act`` returns the actions collector evaluation takes, bit for bit.
"""

from __future__ import annotations

import dataclasses
import threading
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type

from lift3d_rl import keys
from lift3d_rl.cameras import CameraCalibration, PinholeCamera, as_camera
from lift3d_rl.deploy.actions import ActionMeaning
from lift3d_rl.deploy.feed import ObservationFeed
from lift3d_rl.deploy.observation import (
    DEPTH,
    POINT_CLOUD,
    RGB,
    ROBOT_STATE,
    ObservationError,
    parse_observation,
    writable,
)
from lift3d_rl.envs.transforms import CropBox, DepthToPointCloud, FarthestPointSample
from lift3d_rl.threads import torch_threads

__all__ = ["ActResult", "CalibrationMismatchError", "DeployedPolicy"]

class CalibrationMismatchError(ValueError):
    """A camera calibration that differs from the run's (pass ``accept_calibration=True``)."""


@dataclasses.dataclass
class ActResult:
    """What :meth:`DeployedPolicy.act` returns (numpy, CPU; a leading ``B`` when batched).

    Attributes:
        action: ``(A,)`` float32: the action in the units the run was trained on, exactly
            what evaluation sends to the env (which clips it to the action bounds); for a
            run on an imported recording, the normalised training representation.
        physical: per group of dimensions, the clipped action in physical units (see
            :class:`~lift3d_rl.deploy.actions.ActionMeaning`; MetaWorld:
            ``ee_displacement`` in m, ``gripper``; imported recordings: ``position`` in m,
            ``rotation_6d``, ``rotation_matrix``, ``gripper`` and ``recorded``, the action
            in the recording's own columns).
        chunk: ``(T_a, A)``: the chunk the action was taken from (chunked policies, DP3),
            else None.
        chunk_step: index of ``action`` inside ``chunk`` (``(1,)`` int), else None.
        num_valid_points: ``(1,)`` points that survived the crop, before padding.
    """

    action: np.ndarray
    physical: dict[str, np.ndarray]
    chunk: np.ndarray | None = None
    chunk_step: np.ndarray | None = None
    num_valid_points: np.ndarray | None = None


def _as_calibration(camera: CameraCalibration | PinholeCamera) -> CameraCalibration:
    """A camera as a calibration: a simulator camera renders metres (depth_scale 1.0)."""
    if isinstance(camera, CameraCalibration):
        return camera
    return CameraCalibration.from_pinhole(camera, depth_scale=1.0)


class DeployedPolicy:
    """A trained policy with its run's observation pipeline, episode state and action meaning.

    Build it with :func:`load_policy`. One object drives one robot (or one batch of ``B``
    robots) at a time: :meth:`reset` at an episode start, :meth:`act` at every control
    step. :meth:`session` gives an independent episode state over the same weights (a
    server's connections).
    """

    def __init__(self, module: Any, *, config: Any, env_cfg: Any, specs: Any,
                 checkpoint: Path, camera: CameraCalibration | PinholeCamera | None,
                 camera_moves: bool, actions: ActionMeaning, robot_state_doc: str,
                 device: torch.device, torch_threads: int | None,
                 accept_calibration: bool = False) -> None:
        self.module = module
        self.config, self.env_cfg, self.specs = config, env_cfg, specs
        self.checkpoint = checkpoint
        self.run_camera = camera  # the camera the run was trained with
        self.camera = camera  # what act() uses when it is given none
        self.camera_moves = camera_moves
        self.actions = actions
        self.robot_state_doc = robot_state_doc
        self.device = device
        self.torch_threads = torch_threads
        self.accept_calibration = accept_calibration
        self.lock = threading.Lock()  # shared by sessions: one forward at a time
        in_keys = {k[-1] if isinstance(k, tuple) else k for k in getattr(module, "in_keys", [])}
        self.needs_rgb = bool(env_cfg.point_rgb) or keys.PIXELS in in_keys
        self.num_points = int(env_cfg.num_points)
        self.crop = (list(env_cfg.crop_low), list(env_cfg.crop_high))
        self._to_cloud = DepthToPointCloud(
            "unset", crop_low=self.crop[0], crop_high=self.crop[1],
            rgb_key=keys.PIXELS if env_cfg.point_rgb else None)
        self._crop = CropBox(*self.crop)
        self._fps = FarthestPointSample(self.num_points)
        self._accepted: list[Any] = []
        self.reset()

    # -- what the policy expects ----------------------------------------------------------
    @property
    def chunked(self) -> bool:
        return hasattr(self.module, "env_transforms")

    @property
    def image_size(self) -> tuple[int, int] | None:
        cam = self.camera
        if cam is None:
            return None
        return (cam.height, cam.width)

    def metadata(self) -> dict[str, Any]:
        """What the policy expects and returns: keys, shapes, dtypes, units, frames."""
        size = list(self.image_size) if self.image_size else ["H", "W"]
        state = self.specs.robot_state_shape
        obs: dict[str, Any] = {
            DEPTH: {"shape": size, "dtype": "float32 (or integer units)",
                    "units": "z-depth along the optical axis: value * calibration.depth_scale "
                             "= metres; 0, NaN, inf or beyond max_depth: no reading",
                    "required": "this or point_cloud"},
            POINT_CLOUD: {"shape": ["M", 3], "dtype": "float32",
                          "units": "m, world (robot base) frame; cropped to crop_box and "
                                   f"farthest-point sampled to {self.num_points} unless it "
                                   f"is exactly {self.num_points} points inside the box",
                          "required": "this or depth"},
            RGB: {"shape": [*size, 3], "dtype": "uint8", "required": self.needs_rgb},
        }
        if state is not None:
            obs[ROBOT_STATE] = {"shape": list(state), "dtype": "float32",
                                "units": self.robot_state_doc, "required": True}
        cfg = self.config
        chunk = None
        if self.chunked:
            d = cfg.policy.diffusion
            chunk = {"obs_steps": d.obs_steps, "action_steps": d.action_steps,
                     "horizon": d.horizon,
                     "note": "call act at every control step: a new chunk is predicted every "
                             f"{d.action_steps} calls from the last {d.obs_steps} observations"}
        return {
            "checkpoint": str(self.checkpoint), "suite": self.env_cfg.suite,
            "task": self.env_cfg.task, "camera": self.env_cfg.camera,
            "policy": {"name": cfg.policy.name, "encoder": cfg.policy.encoder.name,
                       "method": cfg.policy.method},
            "observation": obs,
            "batch": "a leading batch dimension B on every entry acts for B robots at once",
            "calibration": self._calibration_metadata(),
            "camera_moves": self.camera_moves,
            "frames": "clouds, crop box and end-effector positions in the world frame of the "
                      "run (MetaWorld: the simulator's world; imported data: the robot base "
                      "frame); calibration.camera_to_world maps camera to that frame",
            "crop_box": {"low": self.crop[0], "high": self.crop[1], "units": "m, world frame"},
            "num_points": self.num_points,
            "point_normalization": getattr(cfg.policy.encoder, "normalize", None),
            "action": self.actions.to_dict(),
            "chunk": chunk,
        }

    def _calibration_metadata(self) -> dict[str, Any] | None:
        cam = self.camera
        return None if cam is None else _as_calibration(cam).to_dict()

    # -- the camera ---------------------------------------------------------------------
    def as_camera(self, calibration: Any) -> Any:
        """``calibration`` (a :class:`~lift3d_rl.cameras.CameraCalibration`, its dict or a
        JSON/YAML file, a simulator :class:`~lift3d_rl.cameras.PinholeCamera`) as the camera
        this policy takes."""
        return as_camera(calibration)

    def use_calibration(self, calibration: Any, accept: bool = False) -> None:
        """Make ``calibration`` the camera :meth:`act` uses when it is given none.

        It is checked as :meth:`act` checks one (refused when it differs from the run's
        camera, unless ``accept``), then taken without a check for every later frame.

        Raises:
            CalibrationMismatchError: it differs from the run's camera and ``accept`` is
                False.
        """
        given = self.as_camera(calibration)
        self._check(given, accept)
        self.camera = given
        self._accepted.append(given)

    # -- episodes -----------------------------------------------------------------------
    def session(self) -> DeployedPolicy:
        """A policy over the same weights with its own episode state (reset)."""
        other = object.__new__(type(self))
        other.__dict__.update(self.__dict__)
        other._to_cloud = DepthToPointCloud(
            "unset", crop_low=self.crop[0], crop_high=self.crop[1],
            rgb_key=keys.PIXELS if self.env_cfg.point_rgb else None)
        other._fps = FarthestPointSample(self.num_points)
        other._accepted = list(self._accepted)
        other.reset()
        return other

    def reset(self, which: Sequence[int] | np.ndarray | None = None) -> None:
        """Start a new episode: for every robot (``which=None``), or for the robots
        ``which`` of a batch (indices or a ``(B,)`` bool mask) at their next :meth:`act`."""
        if which is None:
            self._env: TransformedEnv | None = None
            self._td: TensorDictBase | None = None
            self._batch: tuple[int, ...] | None = None
            return
        if self._env is None or not self._batch:
            self.reset()
            return
        mask = np.zeros(self._batch[0], dtype=bool)
        mask[np.asarray(which)] = True
        feed = self._env.base_env
        feed.restart = feed.restart | torch.from_numpy(mask)[:, None]

    # -- one step -----------------------------------------------------------------------
    def act(self, observation: Mapping[str, Any], *, calibration: Any = None,
            accept_calibration: bool | None = None) -> ActResult:
        """The action for this observation (one robot, or a batch with a leading ``B``).

        Args:
            observation: ``depth`` ``(H, W)`` (metres, or integer units times the
                calibration's ``depth_scale``) or ``point_cloud`` ``(M, 3)`` (metres,
                world frame); ``rgb`` ``(H, W, 3)`` uint8 when the run used colour;
                ``robot_state`` ``(S,)``. Numpy arrays or tensors.
            calibration: the camera for this frame: a
                :class:`~lift3d_rl.cameras.CameraCalibration`, its dict, a
                simulator :class:`~lift3d_rl.cameras.PinholeCamera`; default: the policy's
                (the run's simulator camera, or the one given to :func:`load_policy`).
            accept_calibration: use a calibration that differs from the run's camera
                (default: the policy's setting).

        Raises:
            ObservationError: unknown or missing keys, wrong shapes or dtypes, no point
                left after the crop.
            CalibrationMismatchError: the calibration differs from the run's camera.
        """
        obs = self._parse(observation)
        batch = obs["batch"]
        camera, scale = self._camera(calibration, accept_calibration, obs)
        items = [self._one(obs, i, camera, scale) for i in range(batch or 1)]
        fed = cast(TensorDictBase, torch.stack(items)) if batch else items[0]  # TensorDicts
        with self.lock:
            td = self._advance(fed, (batch,) if batch else ())
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                with torch_threads(self.torch_threads):
                    out = self.module(td.to(self.device))
            out = out.to("cpu")
        self._td = out
        action = out.get(keys.ACTION).numpy().copy()
        chunk = out.get(keys.ACTION_CHUNK, None)
        counter = out.get("counter", None) if self.chunked else None
        return ActResult(
            action=action, physical=self.actions.physical(action),
            chunk=None if chunk is None else chunk.numpy().copy(),
            chunk_step=None if counter is None else (counter - 1).numpy().copy(),
            num_valid_points=fed.get(keys.NUM_VALID_POINTS).numpy().copy())

    def _advance(self, fed: TensorDictBase, batch: tuple[int, ...]) -> TensorDictBase:
        """Feed ``fed`` to the episode's env: ``reset`` first, then ``step_and_maybe_reset``."""
        if self._env is not None and self._batch != batch:
            raise ObservationError(
                f"this episode runs a batch of {self._batch or 'one (unbatched)'} robots; got "
                f"{batch or 'one (unbatched)'}: call reset() before changing the batch")
        if self._env is None:
            self._env = self._make_env(fed, batch)
            self._batch = batch
            self._env.base_env.pending = fed
            return self._env.reset()
        feed = self._env.base_env
        feed.pending = fed
        _, td = self._env.step_and_maybe_reset(self._td)
        feed.restart = torch.zeros_like(feed.restart)
        return td

    def _make_env(self, fed: TensorDictBase, batch: tuple[int, ...]) -> TransformedEnv:
        one = fed[(0,) * len(batch)] if batch else fed
        spec = Composite({k: Unbounded(v.shape, dtype=v.dtype) for k, v in one.items()
                          if k != keys.PIXELS})
        if keys.PIXELS in one.keys():
            spec[keys.PIXELS] = Bounded(0, 255, one.get(keys.PIXELS).shape, dtype=torch.uint8)
        base = ObservationFeed(spec, tuple(self.specs.action_shape), self.specs.action_low,
                               self.specs.action_high, torch.Size(batch))
        env = TransformedEnv(base)
        for transform in getattr(self.module, "env_transforms", list)():
            env.append_transform(transform)
        return env

    # -- observation checks and preprocessing ---------------------------------------------
    def _parse(self, observation: Mapping[str, Any]) -> dict[str, Any]:
        return parse_observation(observation, robot_state_shape=self.specs.robot_state_shape,
                                 robot_state_doc=self.robot_state_doc, needs_rgb=self.needs_rgb)

    def _camera(self, calibration: Any, accept: bool | None,
                obs: Mapping[str, Any]) -> tuple[PinholeCamera | None, float]:
        if DEPTH not in obs:
            return None, 1.0
        accept = self.accept_calibration if accept is None else accept
        if calibration is None:
            cam = self.camera
            if cam is None or (self.camera_moves and cam is self.run_camera):
                why = ("its camera moves with the robot" if self.camera_moves else
                       "the run has no camera calibration")
                raise ObservationError(f"a depth image needs a camera calibration here ({why}): "
                                       "pass calibration=... (intrinsics, camera_to_world)")
        else:
            try:
                cam = as_camera(calibration)
            except (TypeError, ValueError) as err:
                raise ObservationError(f"bad calibration: {err}") from None
            self._check(cam, accept)
        if isinstance(cam, CameraCalibration):
            return cam.camera(), cam.depth_scale
        return cam, 1.0

    def _check(self, cam: CameraCalibration | PinholeCamera, accept: bool) -> None:
        """Refuse a calibration unlike the run's (cached: a fixed camera is checked once);
        warn when a new one does not look at the run's crop box."""
        if any(cam == c for c in self._accepted):
            return
        if isinstance(cam, CameraCalibration):  # (Python shows one warning once per place)
            for doubt in cam.pose_warnings(*self.crop):
                warnings.warn(f"calibration: {doubt}", stacklevel=3)
        if accept or self.run_camera is None:
            return
        diffs = _as_calibration(cam).differences(_as_calibration(self.run_camera))
        if self.camera_moves:  # only the intrinsics and size are the run's
            diffs = [d for d in diffs if not d.startswith("camera ")]
        if diffs:
            raise CalibrationMismatchError(
                "the calibration differs from the camera the policy was trained with ("
                + "; ".join(diffs) + "). A policy sees a moved or different camera as a "
                "different scene; to run it anyway pass accept_calibration=True (the server: "
                "--accept-calibration, or accept_calibration in the act request)")
        self._accepted = [*self._accepted[-7:], cam]

    def _one(self, obs: Mapping[str, Any], i: int, camera: PinholeCamera | None,
             scale: float) -> TensorDict:
        """Element ``i``'s observation through the env stack's transforms (as one worker)."""
        batched = bool(obs["batch"])

        def take(name: str) -> np.ndarray:
            return obs[name][i] if batched else obs[name]

        td = TensorDict({}, [])
        if DEPTH in obs:
            if camera is None:
                raise ObservationError("a depth image needs a camera calibration")
            depth = take(DEPTH)
            if tuple(depth.shape) != (camera.height, camera.width):
                raise ObservationError(
                    f"the depth image is {depth.shape[0]}x{depth.shape[1]} (H x W) but the "
                    f"camera calibration is for {camera.height}x{camera.width} (the run: "
                    f"env.image_size={self.env_cfg.image_size}); pass the calibration of this "
                    "camera at this resolution (calibration=...), or resize the image")
            depth = writable(depth, np.float32)
            if scale != 1.0:
                depth = depth * np.float32(scale)
            td.set(keys.DEPTH, torch.from_numpy(depth))
            if RGB in obs and self.needs_rgb:
                rgb = take(RGB)
                if rgb.shape[:2] != depth.shape:
                    raise ObservationError(f"rgb {rgb.shape[:2]} and depth {depth.shape} "
                                           "images differ in size (register them first)")
                td.set(keys.PIXELS, torch.from_numpy(writable(rgb, np.uint8)))
            self._to_cloud.camera = camera
            self._to_cloud(td)
            td.exclude(keys.DEPTH, inplace=True)
        else:
            cloud = torch.from_numpy(writable(take(POINT_CLOUD), np.float32))
            td.set(keys.POINT_CLOUD, cloud)
            self._crop(td)
        cloud = td.get(keys.POINT_CLOUD)
        ready = cloud.shape[0] == self.num_points and bool(torch.isfinite(cloud).all())
        if ready:  # already the run's sampled cloud: FPS would only reorder it
            td.set(keys.NUM_VALID_POINTS, torch.tensor([self.num_points]))
        else:
            try:
                self._fps(td)
            except ValueError as err:
                raise ObservationError(
                    f"{err}. Check the depth units (calibration.depth_scale: metres per unit), "
                    f"the camera_to_world pose, and the run's crop box {self.crop}") from None
        if self.specs.robot_state_shape is not None:
            td.set(keys.ROBOT_STATE, torch.from_numpy(writable(take(ROBOT_STATE), np.float32)))
        return td
