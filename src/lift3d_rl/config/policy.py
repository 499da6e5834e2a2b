"""The policy section (``policy.*``): encoder (and its LoRA adapters), head, diffusion."""

from __future__ import annotations

from dataclasses import dataclass, field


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
