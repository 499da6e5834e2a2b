"""Plain dataclass schemas for every configurable part, plus hydra registration.

Library code takes these dataclasses (never ``DictConfig``), so it is importable and
testable without hydra. Recipes call :func:`register_configs` before ``@hydra.main``
and convert once with ``OmegaConf.to_object``. Every field is consumed somewhere:
a field nobody reads is a bug (see tests).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields
from typing import Any


@dataclass
class EnvConfig:
    """One point-cloud environment of a benchmark suite (``envs/<suite>.yaml``).

    Fields left ``None`` take the suite's default for the task, from its benchmark
    definition (:func:`lift3d_rl.envs.resolve_env_config` fills them in, returning a
    :class:`ResolvedEnvConfig`): MetaWorld has one workspace box, robot state and horizon
    for every task; Adroit has them per task.
    """

    suite: str = "metaworld"  # benchmark suite: a key of lift3d_rl.envs.SUITES
    # One task name, or a list of names of the suite: one policy on all of them
    # (lift3d_rl.envs.task_list; ``'env.task=[reach,assembly]'`` on the command line). ``Any``
    # because structured configs cannot type ``str | list[str]``; validate.py checks it.
    task: Any = "button-press"
    # None: the suite's (MetaWorld "corner", Adroit "vil_camera"); a list of names
    # ('env.camera=[corner,corner2]') fuses their clouds into one (``Any``: see ``task``)
    camera: Any = None
    image_size: int = 224
    num_points: int = 1024
    max_episode_steps: int | None = None  # horizon; None: the suite's for the task
    # World-frame crop box (metres); None: the suite's box for the task.
    crop_low: list[float] | None = None
    crop_high: list[float] | None = None
    point_rgb: bool = False  # also emit per-point colour (needs a lit RGB render)
    render_rgb: bool = False  # also emit ``pixels`` (video, 2D baselines)
    fast_rgb: bool = True  # shadows/reflections/skybox/MSAA off for RGB renders
    keep_depth: bool = False  # keep the ``depth`` map in the TensorDict (demos with store_depth)
    # Entries of the raw observation that form ``robot_state``; None: the suite's for the
    # task (MetaWorld: EE xyz + gripper; Adroit: the arm + hand joint angles).
    robot_state_indices: list[int] | None = None
    terminate_on_success: bool = False
    device: str = "cpu"


@dataclass(eq=False)
class ResolvedEnvConfig(EnvConfig):
    """An :class:`EnvConfig` whose suite defaults are filled in: what
    :func:`lift3d_rl.envs.resolve_env_config` returns and the env stack requires.

    The same fields in the same order (``dataclasses.asdict`` is that of the
    ``EnvConfig``), with the resolved ones (:data:`lift3d_rl.envs.registry.RESOLVED_FIELDS`)
    typed as set and keyword-only without a default, so a resolved config cannot be built
    with one of them missing. Equal to an ``EnvConfig`` with the same values. Never a
    hydra schema: configs are composed as ``EnvConfig`` and resolved afterwards.
    """

    camera: Any = field(kw_only=True)  # a camera name or a list of names (``Any``: see EnvConfig)
    max_episode_steps: int = field(kw_only=True)
    crop_low: list[float] = field(kw_only=True)
    crop_high: list[float] = field(kw_only=True)
    robot_state_indices: list[int] = field(kw_only=True)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, EnvConfig):
            return NotImplemented
        return all(getattr(self, f.name) == getattr(other, f.name) for f in fields(EnvConfig))

    @classmethod
    def of(cls, cfg: EnvConfig, **changes: Any) -> ResolvedEnvConfig:
        """``cfg`` with ``changes`` as a resolved config (``cfg`` itself if it is one and
        nothing changes).

        Raises:
            ValueError: a resolved field is still ``None`` (names them and the fix).
        """
        values = {f.name: getattr(cfg, f.name) for f in fields(EnvConfig)} | changes
        unset = [f.name for f in fields(cls) if f.kw_only and values[f.name] is None]
        if unset:
            raise ValueError(f"resolve the env config first (resolve_env_config): {unset}")
        if isinstance(cfg, ResolvedEnvConfig) and not changes:
            return cfg
        return cls(**values)


@dataclass
class LoRAConfig:
    """LoRA adapters on a ViT's attention input projections (:mod:`lift3d_rl.models.lora`).

    The defaults are peft's usual LoRA on timm's fused ``qkv`` (scale ``alpha / r``, only
    the adapters train); the paper preset sets the official stage-2 choices (rank 2,
    alpha 1, ``alpha / sqrt(r)``, dropout 0.25, separate q/k/v adapters, and the q/k/v
    biases, class token, class position and final norm trained too).
    """

    rank: int = 4
    alpha: float = 8.0
    rslora: bool = False  # scale alpha / sqrt(rank) (rsLoRA, the official code) not alpha / rank
    dropout: float = 0.0  # on the adapter input, train mode only
    # "qkv_fused": one adapter on timm's fused qkv projection (rank r, shared by q, k, v);
    # "qkv_separate": one rank-r adapter each on q, k and v (the official layout)
    targets: str = "qkv_fused"
    # Backbone tensors that train next to the adapters: any of "qkv_bias", "cls_token",
    # "cls_pos", "norm" (the final norm)
    train_extra: list[str] = field(default_factory=list)


@dataclass
class EncoderConfig:
    """Observation encoder. ``name`` picks an entry of the encoder registry."""

    name: str = "lift3d"
    backbone: str = "tiny"  # lifted-ViT backbone name (tiny, clip_vit_b32, dinov2_vit_b14, ...)
    pretrained: bool = False  # pretrained weights: HF hub cache first, else downloaded once
    checkpoint: str | None = None  # local weights file, overrides the hub (no download)
    num_tokens: int = 128
    tokenizer_stages: int = 3
    knn: int = 64
    num_planes: int = 6  # 1, 2, 4 or 6 virtual planes
    # Plane construction (models/lifting.py): "position" (cube faces oriented to keep 3D
    # position) | "mirror" (the textbook faces, mirror-blind; ablation) | "official" (the
    # official 6 perspective views) | "auto": "official" for the lift3d_official_clip
    # backbone (the PEs its stage 1 saw), "position" otherwise.
    lifting: str = "auto"
    positional_embedding: str = "lifted"  # "lifted" | "learned"
    # "lora" | "frozen" | "full". The default fits the default backbone (tiny, random init:
    # nothing pretrained to protect, train every weight); pretrained presets set "lora".
    update: str = "full"
    lora: LoRAConfig = field(default_factory=LoRAConfig)  # update=lora only
    pooling: str = "cls"  # "cls" | "mean" | "max"
    # lift3d: "backbone" (the backbone's class token and position row 0), "copy" (its own
    # copies of them, trainable apart from the PE grid), "new" (its own, trunc-normal
    # std 0.02, as the official Lift3dCLIP initialises them)
    class_token: str = "backbone"
    normalize: str = "workspace"  # "workspace" (fixed box -> [-1, 1]^3) | "unit_sphere"
    # Per-point colour (point_rgb, (N, 3) in [0, 1]) as 3 more input channels per point, as
    # DP3's use_pc_color: pointnet, pointnet_lite, pointnet2 and dp3_encoder read it (the data
    # must carry it: env.point_rgb=true, or an imported 6-channel DP3 cloud); lift3d (its
    # tokenizer and lifted ViT see xyz positions only) and the image encoders ignore it.
    use_color: bool = False


@dataclass
class HeadConfig:
    # "mlp" (paper text) | "bn_mlp" (official code, paper preset) | "ln_mlp" (LayerNorm input)
    name: str = "mlp"
    hidden: list[int] = field(default_factory=lambda: [256, 256, 256])
    dropout: float = 0.0
    output_init_scale: float | None = None  # scale the final Linear's init (e.g. 0.01)


@dataclass
class DiffusionConfig:
    """A diffusion policy over action chunks (``policy.name=diffusion``; DP3's settings).

    The observation features of the last ``obs_steps`` steps condition a 1-D U-Net that
    denoises a ``horizon``-step action sequence (normalised to [-1, 1]); ``action_steps``
    of it are executed before the next prediction.
    """

    horizon: int = 16
    obs_steps: int = 2
    action_steps: int = 8
    train_timesteps: int = 100
    inference_steps: int = 10
    scheduler: str = "ddim"  # diffusers scheduler: "ddim" | "ddpm"
    beta_schedule: str = "squaredcos_cap_v2"
    beta_start: float = 1e-4
    beta_end: float = 0.02
    clip_sample: bool = True
    prediction_type: str = "sample"  # "sample" (DP3) | "epsilon"
    down_dims: list[int] = field(default_factory=lambda: [512, 1024, 2048])
    step_embed_dim: int = 128
    kernel_size: int = 5
    groups: int = 8  # GroupNorm groups of the U-Net
    state_mlp: list[int] = field(default_factory=lambda: [64, 64])  # robot-state MLP widths
    ema: bool = True  # evaluate an exponential moving average of the weights
    ema_power: float = 0.75  # EMA decay = 1 - step ** -power, capped at ema_max_decay
    ema_max_decay: float = 0.9999


@dataclass
class PolicyConfig:
    """``name``: ``"feedforward"`` (encoder -> head, one action per step) or ``"diffusion"``
    (encoder -> conditional U-Net over action chunks, :class:`DiffusionConfig`)."""

    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    head: HeadConfig = field(default_factory=HeadConfig)
    use_robot_state: bool = True
    name: str = "feedforward"
    method: str | None = None  # method name for tables (method presets set it)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    # Task conditioning (lift3d_rl.models.conditioning): "none" | "task_id" (a learned
    # embedding per training task) | "text" (the frozen CLIP text embedding of the task's
    # instruction); where it enters: "film" (on the head's input) | "concat" (appended to
    # the head's input) | "token" (one more token in the lifted ViT's sequence).
    conditioning: str = "none"
    condition_at: str = "film"
    condition_dim: int = 64  # task_id embedding size; concat: the projected condition's
    text_model: str = "openai/clip-vit-base-patch32"  # the stage-1 CLIP (affordance.clip_model)


@dataclass
class DataConfig:
    """Demonstration dataset on disk (see :mod:`lift3d_rl.data`)."""

    root: str = "data/demos"
    train_episodes: int = 25
    val_episodes: int = 5
    train_seed_start: int = 0
    val_seed_start: int = 10_000
    min_success_steps: int = 5
    max_retries: int = 50
    collect_if_missing: bool = True
    store_depth: bool = False
    store_pixels: bool = False
    # Where the demos come from; None: the suite's default (MetaWorld: "scripted", its
    # experts; Adroit: the Minari dataset "D4RL/{task}/expert-v2", replayed and rendered).
    source: str | None = None
    episode_steps: int | None = None  # steps kept per imported episode; None: the suite's
    download: bool = False  # fetch a missing Minari dataset with minari's own client
    # several tasks (env.task=[a,b]): each batch draws every task equally often (smaller
    # tasks' steps repeat within an epoch) instead of in proportion to its steps
    balance_tasks: bool = False
    # Lift3D tokenizer's FPS + kNN groups per training cloud: "memory" (computed once at
    # load) | "disk" (also kept under <root>/token_cache) | "off" (live every step);
    # bypassed under augmentation (lift3d_rl.models.token_cache)
    token_cache: str = "memory"


@dataclass
class OptimConfig:
    optimizer: str = "adam"  # "adam" | "adamw" (decoupled weight decay, DP3)
    lr: float = 1e-3
    betas: list[float] = field(default_factory=lambda: [0.9, 0.999])
    weight_decay: float = 0.0
    schedule: str = "constant"  # "constant" | "cosine"
    warmup_fraction: float = 0.0
    warmup_steps: int | None = None  # overrides warmup_fraction (DP3: 500)
    grad_clip: float | None = None
    batch_size: int = 16
    epochs: int = 100
    max_steps: int | None = None  # cap on gradient steps (tests, quick runs)


@dataclass
class CameraShiftConfig:
    """The camera orbited about its target (the point of its optical axis nearest the
    workspace-box centre); each offset is a ``[low, high]`` range sampled per episode
    (equal ends: a fixed offset)."""

    azimuth: list[float] = field(default_factory=lambda: [0.0, 0.0])  # degrees, about world z
    elevation: list[float] = field(default_factory=lambda: [0.0, 0.0])  # degrees, up positive
    distance: list[float] = field(default_factory=lambda: [0.0, 0.0])  # metres, away positive
    # "true": the cloud uses the moved camera's pose; "nominal": the unmoved pose (a bumped,
    # uncalibrated real camera)
    pose: str = "true"


@dataclass
class DepthNoiseConfig:
    """Depth-sensor noise applied to the depth map before back-projection."""

    preset: str | None = None  # "realsense": the values of DEPTH_NOISE_PRESETS (fields ignored)
    sigma: float = 0.0  # Gaussian std (metres) at zero depth
    sigma_per_m2: float = 0.0  # std growth: sigma + sigma_per_m2 * depth**2
    edge_dropout: float = 0.0  # probability that a pixel at a depth edge reads no depth
    edge_threshold: float = 0.02  # metres: a depth jump to a neighbour larger than this is an edge
    holes: float = 0.0  # fraction of pixels (anywhere) that read no depth
    quantization: float = 0.0  # depth step in metres (0.001: a 1 mm uint16 stream)


@dataclass
class LightingConfig:
    """Lights and appearance (reach the RGB image baselines; depth is unaffected)."""

    intensity: list[float] = field(default_factory=lambda: [1.0, 1.0])  # scale range
    color: float = 0.0  # per-channel light colour change, up to +-this fraction
    direction: float = 0.0  # degrees: directional lights tilted by up to this angle
    table: str = "none"  # "none" | "color" (random plain colour) | "texture" (another material)
    background: str = "none"  # floor and walls: "none" | "color" | "texture"


@dataclass
class DistractorConfig:
    """Extra primitive shapes on the table, away from the task objects (visual only)."""

    count: int = 0
    size: list[float] = field(default_factory=lambda: [0.02, 0.05])  # half-size range, metres
    clearance: float = 0.05  # metres kept from every task geom, goal and object path


@dataclass
class LayoutConfig:
    """Initial object and goal positions from a range ``factor`` times the benchmark's (x, y
    about its centre, clipped to the table); MetaWorld only."""

    factor: float = 1.0


@dataclass
class PerturbConfig:
    """Evaluation-time perturbations (:mod:`lift3d_rl.envs.perturb`). Every sample is drawn
    from ``(seed, episode layout seed)``, so one episode always sees the same scene."""

    seed: int = 0
    camera: CameraShiftConfig = field(default_factory=CameraShiftConfig)
    noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    lighting: LightingConfig = field(default_factory=LightingConfig)
    distractors: DistractorConfig = field(default_factory=DistractorConfig)
    layout: LayoutConfig = field(default_factory=LayoutConfig)


@dataclass
class EvalConfig:
    every_epochs: int = 10
    episodes: int = 25
    seed_start: int = 100_000
    num_envs: int = 1
    parallel: bool = False  # ParallelEnv instead of SerialEnv
    stop_on_success: bool = True
    videos: int = 2
    mode: str = "collector"  # "collector" (TorchRL Collector over Serial/ParallelEnv) | "loop"
    torch_threads: int = 1  # intra-op threads during rollouts (batch-1 inference + renderer)
    # keep the eval workers of a training run between evaluations, and film the videos on
    # a kept one-worker env (training/eval_workers.py, training/video.py): the same seeds,
    # results and actions as fresh workers; false: every evaluation builds its own
    persistent_workers: bool = True
    # Perturbed evaluation (lift3d_rl.envs.perturb): camera, depth noise, lighting,
    # distractors, wider layouts; all off by default.
    perturb: PerturbConfig = field(default_factory=PerturbConfig)


@dataclass
class LoggerConfig:
    backend: str = "csv"  # "csv" | "wandb" | "none"
    project: str = "lift3d_rl"
    exp_name: str = "bc"


@dataclass
class RunConfig:
    """What every training recipe shares (BC, stage-1 MAE): the generic loop reads these.

    ``resume``: a run directory to continue, or ``"auto"`` (continue ``run_dir`` if it holds
    an unfinished run, return its summary if it is finished, else start it). A run
    directory that already holds results is never reused without ``resume`` or
    ``overwrite=true``.
    """

    optim: OptimConfig = field(default_factory=OptimConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    seed: int = 0
    device: str = "cpu"
    run_dir: str | None = None  # default: hydra's output dir, else runs/<exp_name>/<time>
    resume: str | None = None  # a run dir to continue, or "auto"
    overwrite: bool = False  # replace the results already in run_dir
    checkpoint_every_steps: int | None = None  # also write last.pt every N steps (mid-epoch)
    torch_threads: int | None = None  # intra-op threads for training (None: torch's default)
    precision: str = "fp32"  # "fp32" | "bf16" (autocast of forward + loss; fp32 weights/Adam)
    compile: bool = False  # torch.compile the training loss (forward + backward)
    # inductor mode: "default" | "reduce-overhead" (CUDA graphs) | "max-autotune" | ...
    compile_mode: str = "default"


@dataclass
class AugmentConfig:
    """Training-time point-cloud augmentation of sampled batches
    (:mod:`lift3d_rl.envs.transforms.augment`); every option is off at its default."""

    random_fps: int | None = None  # re-pick this many points by FPS from a random start
    jitter: float = 0.0  # per-point Gaussian std, metres
    jitter_clip: float = 0.02  # jitter clipped to +-this, metres
    dropout: float = 0.0  # fraction of points replaced by copies of kept ones
    rotate: float = 0.0  # degrees: rotation about the world z axis through the box centre
    translate: float = 0.0  # metres: uniform shift per axis
    scale: float = 0.0  # scale by 1 +- this about the box centre
    seed: int = 0  # with the run seed and the step: same batches -> same augmentation

    @property
    def enabled(self) -> bool:
        """True when any option augments (the token cache is then bypassed)."""
        return bool(self.random_fps or self.jitter or self.dropout or self.rotate
                    or self.translate or self.scale)


@dataclass
class BCConfig(RunConfig):
    env: EnvConfig = field(default_factory=EnvConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    data: DataConfig = field(default_factory=DataConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)


@dataclass
class CollectConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    data: DataConfig = field(default_factory=DataConfig)
    tasks: list[str] = field(default_factory=list)  # several tasks; empty = env.task
    cameras: list[str] = field(default_factory=list)  # several cameras; empty = env.camera
    overwrite: bool = False  # recollect datasets that already exist
    progress: bool = True  # tqdm bars per split
    # Command-line shorthands; collect.yaml points env.task, env.camera,
    # data.train_episodes and data.train_seed_start at them by interpolation.
    task: str = "button-press"
    camera: str = "corner"
    episodes: int = 25
    seed: int = 0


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


_LEGACY_LORA = {"lora_rank": "rank", "lora_alpha": "alpha", "lora_dropout": "dropout"}


def upgrade_config_dict(d: dict) -> dict:
    """A saved plain-dict config with pre-:class:`LoRAConfig` keys moved to their new place.

    Configs written before LoRA had its own section held ``lora_rank``, ``lora_alpha`` and
    ``lora_dropout`` flat in ``policy.encoder`` (and in ``mae``); they meant the same
    settings as ``lora.rank``, ``lora.alpha`` and ``lora.dropout`` with the other
    ``LoRAConfig`` defaults, so old checkpoints still rebuild the model they trained.
    Returns a new dict; ``d`` is not changed.
    """
    import copy

    out = copy.deepcopy(d)
    encoder = out.get("policy", {}).get("encoder")
    for section in (encoder, out.get("mae")):
        if isinstance(section, dict) and any(k in section for k in _LEGACY_LORA):
            lora = section.setdefault("lora", {})
            for old, new in _LEGACY_LORA.items():
                if old in section:
                    lora[new] = section.pop(old)
            for f in fields(LoRAConfig):  # the other fields' defaults are the old behaviour
                if f.name not in lora:
                    lora[f.name] = dataclasses.asdict(LoRAConfig())[f.name]
    if isinstance(encoder, dict) and "num_planes" in encoder:
        # Written before the lifting option: Lift3D runs used the mirror faces (the
        # position-keeping faces are the default since); other encoders do not lift.
        if "lifting" not in encoder:
            encoder["lifting"] = "mirror" if encoder.get("name") == "lift3d" else "auto"
        encoder.setdefault("class_token", "backbone")  # the only behaviour before the option
    if isinstance(encoder, dict):  # saved before the colour option: no encoder read colour
        encoder.setdefault("use_color", False)
    if "policy" in out:  # BC runs saved before augmentation / perturbed evaluation: both off
        out.setdefault("augment", dataclasses.asdict(AugmentConfig()))
        if isinstance(out.get("eval"), dict):
            out["eval"].setdefault("perturb", dataclasses.asdict(PerturbConfig()))
    return out


def register_configs() -> None:
    """Store the schemas in hydra's ConfigStore (imports hydra lazily)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="bc_schema", node=BCConfig)
    cs.store(name="collect_schema", node=CollectConfig)
    cs.store(name="pretrain_schema", node=PretrainConfig)
