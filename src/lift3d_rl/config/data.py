"""Demonstration data (``data.*``) and the demo-collection recipe's schema."""

from __future__ import annotations

from dataclasses import dataclass, field

from lift3d_rl.config.env import EnvConfig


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
