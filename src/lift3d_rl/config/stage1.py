"""Stage 1, the task-aware MAE pretraining (``recipes/pretrain_mae.py``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lift3d_rl.config.policy import LoRAConfig
from lift3d_rl.config.train import LoggerConfig, RunConfig


@dataclass
class FramesConfig:
    """Stage-1 frame dataset (see :mod:`lift3d_rl.data.frames.store`): where frames come from.

    ``source``: ``"metaworld"`` renders frames along scripted-expert rollouts (offline,
    the default); ``"lerobot"`` converts the LeRobot dataset at ``path`` (v2.x/v3.0 on-disk
    layout); ``"path"`` uses the frame dataset directory at ``path`` as it is.
    """

    source: str = "metaworld"
    root: str = "data/frames"  # where rendered / converted frame datasets are written
    path: str | None = None  # lerobot: the LeRobot dataset directory; path: a frame dataset
    image_size: int = 224  # square side the frames are stored at (the backbone's input)
    every: int = 9  # keep one random frame of every block of k (the paper: 1 in 9)
    # metaworld
    tasks: list[str] = field(default_factory=list)  # empty: the 15 benchmark tasks
    cameras: list[str] = field(default_factory=lambda: ["corner", "corner2"])
    train_episodes: int = 2  # per task
    val_episodes: int = 1  # per task
    seed_start: int = 200_000  # layout seeds, disjoint from demos (0..) and evaluation (100000..)
    val_seed_start: int = 210_000
    max_steps: int = 200
    fast_rgb: bool = False  # false: fully lit frames (shadows, reflections), like real images
    # lerobot
    rgb_key: str | None = None  # e.g. observation.images.rgb (None: the only RGB feature)
    depth_key: str | None = None  # e.g. observation.images.depth (None: the only depth feature)
    depth_scale: float = 1.0  # metres per stored depth unit (0.001 for uint16 millimetres)
    val_fraction: float = 0.1  # lerobot: fraction of episodes held out for validation


@dataclass
class AffordanceConfig:
    """Where the task-relevant ("affordance") patches come from.

    ``source``: ``"sim"`` (the simulator's segmentation of the task objects and the
    gripper, stored with the frames), ``"clip"`` (text-conditioned CLIP attention,
    :mod:`lift3d_rl.models.mae.clip`), ``"random"`` (plain MAE: no affordance patches).
    """

    source: str = "sim"
    threshold: float | None = None  # patch score above which a patch is affordance;
    # None: the source's default (clip: the paper's 0.5; sim: 0.05 of the patch's pixels)
    clip_model: str = "openai/clip-vit-base-patch32"  # HF hub id or a local directory
    prompt: str = "{task}"  # text given to CLIP; {task} is the frame's task description
    batch_size: int = 32  # frames per CLIP forward when the maps are computed


@dataclass
class MAEModelConfig:
    """The task-aware masked autoencoder (Lift3D Sec. 3.2); see :mod:`lift3d_rl.models.mae`."""

    backbone: str = "tiny"  # the stage-2 backbone names (tiny, clip_vit_b32, dinov2_vit_b14)
    pretrained: bool = False
    checkpoint: str | None = None  # local weights for the backbone (timm layout)
    lora: LoRAConfig = field(default_factory=LoRAConfig)  # train_extra must stay empty
    mask_ratio: float = 0.75  # r: fraction of patches masked (affordance first)
    target: str = "depth"  # "depth" | "rgb" | "rgb+depth" (Table 2 ablation)
    distill: bool = True  # L1 distillation to the frozen encoder on visible tokens
    distill_weight: float = 1.0
    recon_weight: float = 1.0
    distill_cls: bool = True  # also distil the class token (stage 2 pools it)
    depth_norm: str = "image"  # "image" | "patch" | "metric" (see models/mae/targets.py)
    max_depth: float = 3.0  # metres; farther readings (background) are clamped to it
    decoder_dim: int = 128
    decoder_depth: int = 2
    decoder_heads: int = 4


@dataclass
class MAEEvalConfig:
    every_epochs: int = 1  # validation loss + the reconstruction grid every N epochs
    grid_frames: int = 4  # validation frames shown in reconstructions.png
    max_frames: int | None = None  # cap on validation frames per evaluation (None: all)


@dataclass
class PretrainConfig(RunConfig):
    """Stage 1: task-aware MAE pretraining (``recipes/pretrain_mae.py``)."""

    frames: FramesConfig = field(default_factory=FramesConfig)
    affordance: AffordanceConfig = field(default_factory=AffordanceConfig)
    mae: MAEModelConfig = field(default_factory=MAEModelConfig)
    eval: MAEEvalConfig = field(default_factory=MAEEvalConfig)
    logger: LoggerConfig = field(default_factory=lambda: LoggerConfig(exp_name="mae"))
