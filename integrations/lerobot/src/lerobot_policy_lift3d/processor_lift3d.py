"""Pre/post processors: LeRobot's steps around our depth -> point-cloud step.

Imported by the package's ``__init__`` (so the step is registered when LeRobot loads a
saved ``policy_preprocessor.json``): lift3d_rl itself is imported on first use only.

Preprocessor: rename -> add batch dim -> :class:`Lift3DDepthToCloudStep` (each calibrated
camera's depth -> one fused, cropped, FPS-sampled cloud per frame, lift3d_rl's own
:class:`~lift3d_rl.data.recordings.CloudBuilder`, as our importer and ``DeployedPolicy``
make them) -> device -> normalise (state, action; the cloud stays in metres).
A policy of ready clouds (no calibration, ``observation.pointcloud`` an input: a
simulator run, ``--env.type=lift3d_metaworld``) has no cloud step; its clouds pass as they are.
Postprocessor: unnormalise the action -> CPU.

Depth units: LeRobot hands depth in millimetres (``depth_output_unit="mm"``): frames
recorded as ``"mm"`` come as stored (a RealSense's raw z16 counts), frames recorded in
metres are multiplied by 1000 by its reader. So a camera whose calibration reads stored
*metres* (``depth_scale: 1.0``) is read at 0.001 m per value here, and any other camera
at its own ``depth_scale`` (0.001 for millimetres, 0.00025 for an L515's counts).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    ObservationProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
)
from lerobot.processor.factory import (
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)

from lerobot_policy_lift3d.configuration_lift3d import CLOUD_KEY, _PointCloudPolicyConfig

__all__ = ["Lift3DDepthToCloudStep", "lerobot_depth_calibration",
           "make_lift3d_dp3_pre_post_processors", "make_lift3d_pointnet_pre_post_processors",
           "make_lift3d_pre_post_processors"]

STEP_NAME = "lift3d_depth_to_cloud"  # not DP3 PR #4696's "depth_to_pointcloud_processor"


def lerobot_depth_calibration(calibration: dict[str, Any]) -> Any:
    """The calibration with each camera's ``depth_scale`` for the values LeRobot hands
    (millimetres: metre recordings are scaled by 1000 on read; see the module docstring)."""
    from lerobot_policy_lift3d._lift3d import CameraRig  # lazily: this module is light

    cal = CameraRig.from_dict(calibration, source="policy.calibration")
    cams = tuple(dataclasses.replace(c, depth_scale=0.001) if c.depth_scale == 1.0 else c
                 for c in cal.cameras)
    return dataclasses.replace(cal, cameras=cams)


@ProcessorStepRegistry.register(name=STEP_NAME)
@dataclass
class Lift3DDepthToCloudStep(ObservationProcessorStep):
    """Depth features of the calibrated cameras -> ``observation.pointcloud``.

    Takes each camera's depth (its calibration ``key``) as ``(..., 1, H, W)`` or
    ``(..., H, W, 1)`` / ``(..., H, W)`` (tensors or arrays; leading batch and history
    dims kept) and writes ``(..., num_points, 3)`` float32 world-frame points. The depth
    (and, with ``drop_images``, every other camera image) leaves the observation. An
    observation that already holds ``observation.pointcloud`` and no depth passes as is.
    """

    calibration: dict[str, Any] = field(default_factory=dict)
    num_points: int = 1024
    crop_low: list[float] | None = None
    crop_high: list[float] | None = None
    fps_method: str = "bucket"
    cloud_key: str = CLOUD_KEY
    drop_images: bool = True
    # keep each training frame's cloud in memory, keyed by the dataset's frame ``index``
    # (and the history step): every epoch after the first reuses them, as our recipes'
    # cached clouds (num_points * 12 bytes a frame); frames without an index (a robot's,
    # an env's) are always rebuilt
    cache_clouds: bool = False

    def __post_init__(self) -> None:
        self._builder: Any = None
        self._cache: dict[tuple[int, int], torch.Tensor] = {}
        self._index: Any = None

    def __call__(self, transition: Any) -> Any:
        from lerobot.processor import TransitionKey

        comp = transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}
        self._index = comp.get("index") if self.cache_clouds else None
        try:
            return super().__call__(transition)
        finally:
            self._index = None

    @property
    def builder(self) -> Any:
        """The :class:`~lift3d_rl.data.recordings.CloudBuilder` (made on first use)."""
        if self._builder is None:
            from lerobot_policy_lift3d._lift3d import CloudBuilder


            self._builder = CloudBuilder(lerobot_depth_calibration(self.calibration),
                                         self.num_points, crop_low=self.crop_low,
                                         crop_high=self.crop_high, fps_method=self.fps_method)
        return self._builder

    def _frames(self, value: Any, h: int, w: int, key: str) -> tuple[np.ndarray, tuple]:
        arr = value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)
        if arr.shape[-2:] == (h, w):  # (..., [1,] H, W)
            lead = arr.shape[:-3] if arr.ndim >= 3 and arr.shape[-3] == 1 else arr.shape[:-2]
        elif arr.shape[-3:] == (h, w, 1):  # (..., H, W, 1), a robot's raw frame
            lead = arr.shape[:-3]
        else:
            raise ValueError(f"depth feature {key!r} is {tuple(arr.shape)}; its calibration is "
                             f"for {h}x{w} (H x W) frames")
        return arr.reshape(-1, h, w), tuple(lead)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        builder = self.builder
        cams = builder.calibration.cameras
        missing = [c.key for c in cams if c.key not in observation]
        if missing and self.cloud_key in observation:  # a source of ready clouds (a sim env)
            return dict(observation)
        if missing:
            raise KeyError(f"{STEP_NAME}: the observation has no depth feature {missing} "
                           f"(it has {sorted(observation)})")
        frames, lead = [], None
        for c in cams:
            arr, lead_c = self._frames(observation[c.key], c.height, c.width, str(c.key))
            if lead is not None and lead_c != lead:
                raise ValueError(f"cameras' depth batches differ: {lead} vs {lead_c}")
            frames.append(arr)
            lead = lead_c
        assert lead is not None
        n = frames[0].shape[0]
        keys: list[tuple[int, int]] | None = None
        if self._index is not None and len(lead) >= 1:
            index = torch.as_tensor(self._index).reshape(-1)
            if index.numel() == lead[0]:
                steps = n // lead[0]
                keys = [(int(index[i // steps]), i % steps) for i in range(n)]
        clouds = []
        for i in range(n):
            cloud = self._cache.get(keys[i]) if keys is not None else None
            if cloud is None:
                cloud = builder(builder.to_metres([f[i] for f in frames]))[0]
                if keys is not None:
                    self._cache[keys[i]] = cloud
            clouds.append(cloud)
        out = dict(observation)
        out[self.cloud_key] = torch.stack(clouds).reshape(*lead, self.num_points, 3).float()
        for c in cams:
            out.pop(str(c.key), None)
        if self.drop_images:
            for k in [k for k in out if k.startswith("observation.image")]:
                out.pop(k)
        return out

    def get_config(self) -> dict[str, Any]:
        return {"calibration": self.calibration, "num_points": self.num_points,
                "crop_low": self.crop_low, "crop_high": self.crop_high,
                "fps_method": self.fps_method, "cloud_key": self.cloud_key,
                "drop_images": self.drop_images, "cache_clouds": self.cache_clouds}

    def transform_features(self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
                           ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        obs = dict(features.get(PipelineFeatureType.OBSERVATION, {}))
        keys = {str(c.get("key")) for c in (self.calibration.get("cameras") or {}).values()}
        for k in list(obs):
            if k in keys or (self.drop_images and k.startswith("observation.image")):
                obs.pop(k)
        obs[self.cloud_key] = PolicyFeature(type=FeatureType.ENV, shape=(self.num_points, 3))
        return {**features, PipelineFeatureType.OBSERVATION: obs}


def cloud_step(config: _PointCloudPolicyConfig) -> Lift3DDepthToCloudStep | None:
    """The depth -> cloud step; None for a policy of ready clouds (no calibration)."""
    if config.takes_clouds:
        return None
    if config.calibration is None:
        config.validate_features()  # raises, saying what to pass
    return Lift3DDepthToCloudStep(
        calibration=dict(config.calibration or {}), num_points=config.num_points,
        crop_low=config.crop_low, crop_high=config.crop_high, fps_method=config.fps_method,
        cache_clouds=config.cache_clouds)


def make_lift3d_pre_post_processors(
    config: _PointCloudPolicyConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
           PolicyProcessorPipeline[PolicyAction, PolicyAction]]:
    """LeRobot's default steps with the depth -> cloud step before the device move."""
    s = make_default_policy_processor_steps(config, dataset_stats)
    return make_policy_processor_pipelines(
        input_steps=[step for step in (s.rename_observations, s.add_batch_dim,
                                       cloud_step(config), s.to_device, s.normalize)
                     if step is not None],
        output_steps=[s.unnormalize, s.to_cpu])


make_lift3d_pointnet_pre_post_processors = make_lift3d_pre_post_processors
make_lift3d_dp3_pre_post_processors = make_lift3d_pre_post_processors
