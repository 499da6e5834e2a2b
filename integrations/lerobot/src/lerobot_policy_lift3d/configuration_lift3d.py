"""``--policy.type=lift3d`` (and ``lift3d_pointnet``, ``lift3d_dp3``): the policies' configs.

The encoder, head and diffusion settings are lift3d_rl's own dataclasses
(:class:`lift3d_rl.config.EncoderConfig`, ``HeadConfig``, ``DiffusionConfig``), so every
option of our recipes is an option here: ``--policy.encoder.backbone=tiny
--policy.encoder.num_tokens=16 --policy.head.hidden=[64]``.

LeRobot records no camera calibration, so the config carries it (``calibration``, the
:mod:`lift3d_rl.cameras.rig` layout: per camera its intrinsics, ``camera_to_world``,
``depth_scale`` and ``key``, the depth feature); ``--policy.calibration_file=cal.yaml``
reads it once into the config, so ``config.json`` of every checkpoint holds it. Without
either, the dataset's ``meta/calibration.yaml`` is used (when the policy is made from a
dataset). The depth -> point-cloud step of the preprocessor
(:class:`~lerobot_policy_lift3d.processor_lift3d.Lift3DDepthToCloudStep`) builds the clouds
from it with lift3d_rl's :class:`~lift3d_rl.data.recordings.CloudBuilder`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType
from lerobot.optim import AdamWConfig
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig

# the only lift3d_rl names this light module needs (LeRobot imports it in every command)
from lift3d_rl.config import DiffusionConfig, EncoderConfig, HeadConfig

__all__ = ["CLOUD_KEY", "Lift3DConfig", "Lift3DDP3Config", "Lift3DPointNetConfig",
           "load_calibration_dict"]

CLOUD_KEY = "observation.pointcloud"  # what the depth -> cloud step writes (B, [T,] N, 3)
STATE_KEY = "observation.state"


def load_calibration_dict(path: str | Path) -> dict[str, Any]:
    """A calibration file (YAML/JSON, lift3d_rl's layout), checked, as plain containers."""
    from lift3d_rl.cameras import CameraRig

    return CameraRig.load(path).to_dict()


def _default_norm() -> dict[str, NormalizationMode]:
    # as recipes/bc_offline.py: the state as recorded, the action z-scored (its mean/std);
    # depth frames become clouds before normalisation and clouds stay in metres (the
    # encoders normalise them with the workspace box). This also keeps LeRobot checkpoints
    # and ours convertible both ways (convert.py).
    return {"VISUAL": NormalizationMode.IDENTITY, "STATE": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.MEAN_STD}


@dataclass
class _PointCloudPolicyConfig(PreTrainedConfig):
    """What every point-cloud policy of the plugin shares (see the module docstring)."""

    n_obs_steps: int = 1
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    head: HeadConfig = field(default_factory=HeadConfig)
    use_robot_state: bool = True

    # the clouds (as lift3d_rl's importer makes them: --num-points, --crop-low/high)
    num_points: int = 1024
    crop_low: list[float] | None = None  # world-frame crop box, metres; also the workspace
    crop_high: list[float] | None = None  # box the encoder normalises points with
    # the box the encoder maps to [-1, 1]^3 (normalize=workspace); None: the crop box
    workspace_low: list[float] | None = None
    workspace_high: list[float] | None = None
    fps_method: str = "bucket"
    calibration: dict[str, Any] | None = None  # lift3d_rl.cameras.rig layout
    calibration_file: str | None = None  # read into `calibration` (then cleared)
    # training: build each dataset frame's cloud once and reuse it in later epochs
    # (lerobot-train --policy.cache_clouds=true; the preprocessor's lift3d_depth_to_cloud)
    cache_clouds: bool = False

    # one action per step (feedforward heads)
    chunk_size: int = 1
    n_action_steps: int = 1

    normalization_mapping: dict[str, NormalizationMode] = field(default_factory=_default_norm)

    # training presets (lerobot-train --use_policy_training_preset, the default)
    optimizer_lr: float = 1e-4
    optimizer_betas: tuple[float, float] = (0.9, 0.999)
    optimizer_eps: float = 1e-8
    optimizer_weight_decay: float = 0.0
    optimizer_grad_clip_norm: float = 10.0
    scheduler_warmup_steps: int = 0
    scheduler_decay_steps: int = 0  # 0: a constant learning rate (no scheduler)
    scheduler_decay_lr: float = 1e-6

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.encoder, dict):  # a config.json read without draccus
            self.encoder = EncoderConfig(**self.encoder)
        if self.calibration_file:
            self.calibration = load_calibration_dict(self.calibration_file)
            self.calibration_file = None
        if self.n_action_steps > self.chunk_size:
            raise ValueError(f"n_action_steps ({self.n_action_steps}) must be <= chunk_size "
                             f"({self.chunk_size})")
        if (self.crop_low is None) != (self.crop_high is None):
            raise ValueError("set both policy.crop_low and policy.crop_high (or neither)")

    # -- LeRobot's contract -------------------------------------------------------------
    @property
    def observation_delta_indices(self) -> list[int] | None:
        return None if self.n_obs_steps == 1 else list(range(1 - self.n_obs_steps, 1))

    @property
    def action_delta_indices(self) -> list[int] | None:
        return None if self.chunk_size == 1 else list(range(self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(lr=self.optimizer_lr, betas=self.optimizer_betas,
                           eps=self.optimizer_eps, weight_decay=self.optimizer_weight_decay,
                           grad_clip_norm=self.optimizer_grad_clip_norm)

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig | None:
        if self.scheduler_decay_steps <= 0:
            return None
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=self.scheduler_warmup_steps,
            num_decay_steps=self.scheduler_decay_steps, peak_lr=self.optimizer_lr,
            decay_lr=self.scheduler_decay_lr)

    # -- the depth features and the calibration -------------------------------------------
    def calibration_or_dataset(self, dataset_root: str | Path | None) -> dict[str, Any] | None:
        """``calibration``, else (and then kept) the dataset's ``meta/calibration.*``."""
        if self.calibration is None and dataset_root is not None:
            for name in ("calibration.yaml", "calibration.yml", "calibration.json"):
                path = Path(dataset_root) / "meta" / name
                if path.is_file():
                    self.calibration = load_calibration_dict(path)
                    break
        return self.calibration

    @property
    def depth_features(self) -> list[str]:
        """The depth features the clouds are made of: each calibrated camera's ``key``."""
        if self.calibration is None:
            return []
        cams = self.calibration.get("cameras") or {}
        return [str(c.get("key") or f"observation.images.{n}_depth") for n, c in cams.items()]

    @property
    def takes_clouds(self) -> bool:
        """No calibration and ``observation.pointcloud`` an input: ready clouds (a
        simulator's, ``--env.type=lift3d_metaworld``) go to the policy as they are."""
        return self.calibration is None and CLOUD_KEY in (self.input_features or {})

    def validate_features(self) -> None:
        if self.calibration is None and not self.takes_clouds:
            raise ValueError(
                f"policy.type={self.type} makes point clouds from depth and needs each "
                "camera's calibration, which LeRobot does not record: pass "
                "--policy.calibration_file=cal.yaml (lift3d_rl.cameras.rig layout: per "
                "camera fx, fy, cx, cy, camera_to_world, depth_scale and key, the depth "
                "feature, e.g. observation.images.front_depth), or put it at "
                "<dataset>/meta/calibration.yaml")
        feats = self.input_features or {}
        for key in self.depth_features:
            if key not in feats:
                raise ValueError(
                    f"policy.type={self.type} needs the depth feature {key!r} (the calibrated "
                    f"camera's key) but the dataset's inputs are {sorted(feats)}: record depth "
                    "(use_depth=True: observation.images.<cam>_depth) or fix the camera's "
                    "key in the calibration")
            if feats[key].type is not FeatureType.VISUAL:
                raise ValueError(f"{key!r} is a {feats[key].type} feature, not a depth image")
        if self.use_robot_state and STATE_KEY not in feats:
            raise ValueError(f"policy.use_robot_state=true needs {STATE_KEY!r}; the inputs are "
                             f"{sorted(feats)} (or set --policy.use_robot_state=false)")
        if not self.output_features or "action" not in self.output_features:
            raise ValueError("the policy needs an 'action' output feature")
        if self.encoder.normalize == "workspace" and self.workspace_box is None:
            raise ValueError(
                "encoder.normalize=workspace maps the crop box to [-1, 1]^3: set "
                "--policy.crop_low=[x,y,z] --policy.crop_high=[x,y,z] (metres, the "
                "calibration's frame), or --policy.encoder.normalize=unit_sphere")

    @property
    def workspace_box(self) -> tuple[list[float], list[float]] | None:
        if self.workspace_low is not None and self.workspace_high is not None:
            return list(self.workspace_low), list(self.workspace_high)
        if self.crop_low is not None and self.crop_high is not None:
            return list(self.crop_low), list(self.crop_high)
        return None

    def lift3d_policy_config(self) -> Any:
        """Our :class:`lift3d_rl.config.PolicyConfig` for these settings."""
        from lift3d_rl.config import PolicyConfig

        return PolicyConfig(encoder=dataclasses.replace(self.encoder),
                            head=dataclasses.replace(self.head),
                            use_robot_state=self.use_robot_state)


@PreTrainedConfig.register_subclass("lift3d")
@dataclass
class Lift3DConfig(_PointCloudPolicyConfig):
    """Lift3D: point tokenizer + lifted 2D ViT + MLP head (``encoder.name=lift3d``)."""

    encoder: EncoderConfig = field(default_factory=lambda: EncoderConfig(name="lift3d"))


@PreTrainedConfig.register_subclass("lift3d_pointnet")
@dataclass
class Lift3DPointNetConfig(_PointCloudPolicyConfig):
    """The PointNet baseline (``encoder.name=pointnet``; ``pointnet_lite``, ``pointnet2``)."""

    encoder: EncoderConfig = field(default_factory=lambda: EncoderConfig(name="pointnet"))


@PreTrainedConfig.register_subclass("lift3d_dp3")
@dataclass
class Lift3DDP3Config(_PointCloudPolicyConfig):
    """DP3: the DP3 encoder conditioning a diffusion U-Net over action chunks.

    ``diffusion.obs_steps`` observations (``n_obs_steps``), ``diffusion.horizon`` actions
    (``chunk_size``), ``diffusion.action_steps`` executed (``n_action_steps``); actions are
    normalised to [-1, 1] by LeRobot's MIN_MAX (DP3's limits normaliser)."""

    encoder: EncoderConfig = field(default_factory=lambda: EncoderConfig(name="dp3_encoder"))
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    normalization_mapping: dict[str, NormalizationMode] = field(default_factory=lambda: {
        "VISUAL": NormalizationMode.IDENTITY, "STATE": NormalizationMode.MIN_MAX,
        "ACTION": NormalizationMode.MIN_MAX})

    def __post_init__(self) -> None:
        d = self.diffusion
        self.n_obs_steps, self.chunk_size, self.n_action_steps = (
            d.obs_steps, d.horizon, d.action_steps)
        super().__post_init__()

    @property
    def action_delta_indices(self) -> list[int]:
        start = 1 - self.diffusion.obs_steps
        return list(range(start, start + self.diffusion.horizon))

    def lift3d_policy_config(self) -> Any:
        cfg = super().lift3d_policy_config()
        cfg.name, cfg.diffusion = "diffusion", dataclasses.replace(self.diffusion)
        return cfg
