"""Rollout evaluation (``eval.*``) and its perturbations (``eval.perturb.*``)."""

from __future__ import annotations

from dataclasses import dataclass, field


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
