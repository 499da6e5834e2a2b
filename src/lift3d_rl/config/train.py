"""What every training run shares (optimiser, logger, run directory) and the BC run."""

from __future__ import annotations

from dataclasses import dataclass, field

from lift3d_rl.config.data import DataConfig
from lift3d_rl.config.env import EnvConfig
from lift3d_rl.config.evaluation import EvalConfig
from lift3d_rl.config.policy import PolicyConfig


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
