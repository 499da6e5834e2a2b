"""The pieces of the behaviour-cloning loop: builders, run directory, epoch sampler, state.

:func:`train` is the loop the recipe runs (TorchRL sota-implementations style: a short
visible loop over ``make_*`` builders); everything it calls lives here or in the
sibling modules.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import time
from collections.abc import Callable, Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase

from lift3d_rl.atomic import write_text_atomic
from lift3d_rl.config import BCConfig, DataConfig, EnvConfig
from lift3d_rl.training import checkpoint as ckpt
from lift3d_rl.training import distributed
from lift3d_rl.training.distributed import DistInfo

PolicyFactory = Callable[[BCConfig], TensorDictModuleBase]
DataFactory = Callable[[EnvConfig, DataConfig], tuple[TensorDict, TensorDict]]


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (all devices)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def as_bc_config(cfg: Any) -> BCConfig:
    """A :class:`BCConfig` from itself or a hydra ``DictConfig`` of the ``bc_schema``, with
    the env's suite defaults filled in (horizon, crop box, robot state of the task)."""
    if not isinstance(cfg, BCConfig):
        from omegaconf import OmegaConf

        cfg = OmegaConf.to_object(cfg)
        if not isinstance(cfg, BCConfig):
            raise TypeError(
                f"expected a BCConfig (compose with bc_schema); got {type(cfg).__name__}")
    from lift3d_rl.envs.suite import resolve_env_config

    return dataclasses.replace(cfg, env=resolve_env_config(cfg.env))


def validate_config(cfg: BCConfig) -> None:
    """Reject settings the loop cannot run with, naming the option to fix."""
    checks = [
        (cfg.optim.epochs >= 1, f"optim.epochs must be >= 1; got {cfg.optim.epochs}"),
        (cfg.optim.max_steps is None or cfg.optim.max_steps >= 1,
         f"optim.max_steps must be >= 1 or null; got {cfg.optim.max_steps}"),
        (cfg.eval.every_epochs >= 1,
         f"eval.every_epochs must be >= 1; got {cfg.eval.every_epochs}"),
        (cfg.eval.num_envs >= 1, f"eval.num_envs must be >= 1; got {cfg.eval.num_envs}"),
        (cfg.eval.videos >= 0, f"eval.videos must be >= 0; got {cfg.eval.videos}"),
        (cfg.checkpoint_every_steps is None or cfg.checkpoint_every_steps >= 1,
         f"checkpoint_every_steps must be >= 1 or null; got {cfg.checkpoint_every_steps}"),
    ]
    for ok, msg in checks:
        if not ok:
            raise ValueError(msg)


def config_dict(cfg: BCConfig) -> dict[str, Any]:
    """The config as plain data (what checkpoints and ``config.yaml`` store)."""
    return dataclasses.asdict(cfg)


def make_policy_default(cfg: BCConfig, env_factory: Any = None) -> TensorDictModuleBase:
    """``make_policy_for_env``: action and robot-state sizes from the env's specs.

    Args:
        cfg: the run config.
        env_factory: ``make_env``-like callable whose env gives the specs (default
            ``lift3d_rl.envs.make_env``, cached per config).
    """
    from lift3d_rl.envs.suite import env_specs
    from lift3d_rl.models import make_policy_for_env

    return make_policy_for_env(cfg.policy, cfg.env, env_specs(cfg.env, env_factory))


def load_demo_splits(env_cfg: EnvConfig, data_cfg: DataConfig) -> tuple[TensorDict, TensorDict]:
    """Train and validation demos as flat TensorDicts, collecting them first if missing.

    Under DDP rank 0 collects while the others wait. Without ``data.collect_if_missing``
    a missing dataset raises the data package's error, which names the collect command.
    """
    from lift3d_rl.data import ensure_demos, load_split
    from lift3d_rl.envs.suite import env_specs

    if data_cfg.collect_if_missing:
        if distributed.current().is_main:
            ensure_demos(env_cfg, data_cfg)
        distributed.barrier()
    specs = env_specs(env_cfg)  # the policy's sizes: the dataset must match them
    return (load_split(env_cfg, data_cfg, "train", specs=specs),
            load_split(env_cfg, data_cfg, "val", specs=specs))


class EpochSampler:
    """Seeded shuffled mini-batches of one epoch, sharded across DDP ranks.

    Epoch ``e``'s permutation comes from a generator seeded with ``(seed, e)``, so a
    resumed run replays exactly the same batches without storing generator state. Rank
    ``r`` of ``w`` takes ``perm[r::w]`` (truncated to equal length, like
    ``DistributedSampler(drop_last=True)``). A trailing batch of one sample is dropped
    (BatchNorm heads cannot train on it).

    Args:
        num_samples: training-split size.
        batch_size: per-rank batch size.
        seed: run seed.
        dist_info: rank and world size.
    """

    def __init__(self, num_samples: int, batch_size: int, seed: int,
                 dist_info: DistInfo | None = None) -> None:
        info = dist_info or DistInfo()
        if batch_size < 1:
            raise ValueError(f"optim.batch_size must be >= 1; got {batch_size}")
        self.per_rank = num_samples // info.world_size
        if self.per_rank < 2:
            raise ValueError(f"{num_samples} training samples are too few for "
                             f"{info.world_size} rank(s); collect more demos")
        self.num_samples, self.batch_size, self.seed, self.info = (
            num_samples, batch_size, seed, info)
        full, rest = divmod(self.per_rank, batch_size)
        self.steps_per_epoch = full + (1 if rest >= 2 else 0)

    def permutation(self, epoch: int) -> torch.Tensor:
        """This rank's sample order for ``epoch`` (``(per_rank,)`` int64)."""
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
        perm = torch.randperm(self.num_samples, generator=g)
        return perm[self.info.rank :: self.info.world_size][: self.per_rank]

    def batches(self, epoch: int, skip: int = 0) -> Iterator[torch.Tensor]:
        """Index batches of ``epoch``, starting after the first ``skip`` ones."""
        perm = self.permutation(epoch)
        for i in range(skip, self.steps_per_epoch):
            yield perm[i * self.batch_size : (i + 1) * self.batch_size]


@dataclasses.dataclass
class TrainState:
    """Counters saved in checkpoints (plain data)."""

    epoch: int = 0  # completed epochs
    step: int = 0  # gradient steps so far
    step_in_epoch: int = 0  # steps done in the current (unfinished) epoch
    best_success_rate: float = -1.0
    best_epoch: int = -1
    last_success_rate: float = float("nan")
    last_eval_epoch: int = -1
    elapsed_s: float = 0.0  # wall time of earlier parts of a resumed run
    logger_run_id: str | None = None  # wandb run id, reused on resume
    rows: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainState:
        return cls(**d)


class RunDir:
    """Paths of one run's outputs (``config.yaml``, checkpoints, metrics, plot, videos)."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        self.config = self.root / "config.yaml"
        self.last = self.root / "checkpoints" / "last.pt"
        self.best = self.root / "checkpoints" / "best.pt"
        self.metrics = self.root / "metrics.csv"
        self.plot = self.root / "success_rate.png"
        self.videos = self.root / "videos"
        self.summary = self.root / "summary.json"


def resolve_run_dir(cfg: BCConfig) -> RunDir:
    """``cfg.resume`` > ``cfg.run_dir`` > hydra's output dir > ``runs/<exp_name>/<time>``.

    Under DDP rank 0 decides and broadcasts, so every rank uses the same directory.
    """
    if cfg.resume:
        root: str = cfg.resume
        if not RunDir(root).last.is_file():
            raise FileNotFoundError(f"resume={root!r}: no checkpoints/last.pt there")
    elif cfg.run_dir:
        root = cfg.run_dir
    else:
        root = _hydra_output_dir() or str(
            Path("runs") / cfg.logger.exp_name / datetime.now().strftime("%Y-%m-%d_%H-%M-%S"))
    return RunDir(distributed.broadcast_object(root))


def _hydra_output_dir() -> str | None:
    try:
        from hydra.core.hydra_config import HydraConfig

        return HydraConfig.get().runtime.output_dir if HydraConfig.initialized() else None
    except ImportError:
        return None


def write_config_yaml(cfg: BCConfig, path: Path) -> None:
    """The resolved config as YAML (temp file + rename)."""
    from omegaconf import OmegaConf

    write_text_atomic(OmegaConf.to_yaml(OmegaConf.structured(cfg)), path)


def write_json_atomic(data: dict[str, Any], path: Path) -> None:
    write_text_atomic(json.dumps(data, indent=2, sort_keys=True, default=_json_default) + "\n",
                      path)


def _json_default(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def restore(run: RunDir, cfg: BCConfig, policy: torch.nn.Module,
            optimizer: torch.optim.Optimizer,
            scheduler: torch.optim.lr_scheduler.LRScheduler) -> TrainState:
    """Load ``last.pt`` into the policy/optimizer/scheduler, restore RNG, return counters.

    Raises:
        CheckpointMismatchError: if the config differs (listing the keys) or the policy's
            parameters differ from the checkpoint's (listing the keys).
    """
    payload = ckpt.load_checkpoint(run.last)
    ckpt.check_config_matches(payload["config"], config_dict(cfg))
    ckpt.load_model_state(policy, payload["model"])
    optimizer.load_state_dict(payload["optimizer"])
    if payload["scheduler"] is not None:
        scheduler.load_state_dict(payload["scheduler"])
    ckpt.set_rng_state(payload["rng"])
    return TrainState.from_dict(payload["counters"])


def save(path: Path, cfg: BCConfig, state: TrainState, policy: torch.nn.Module,
         optimizer: torch.optim.Optimizer, scheduler, rng_state: dict[str, Any]) -> None:
    ckpt.save_checkpoint(path, model=policy, optimizer=optimizer, scheduler=scheduler,
                         config=config_dict(cfg), counters=state.to_dict(),
                         rng_state=rng_state)


def summary(cfg: BCConfig, state: TrainState, policy: torch.nn.Module, wall_s: float,
            run: RunDir, videos: list[Path]) -> dict[str, Any]:
    """What ``summary.json`` holds: best and last success rate, epoch of best, times, sizes."""
    from lift3d_rl.models.policy import count_parameters

    trainable, total = count_parameters(policy)
    d = cfg.data
    return {
        "task": cfg.env.task, "camera": cfg.env.camera,
        "encoder": cfg.policy.encoder.name, "backbone": cfg.policy.encoder.backbone,
        "best_success_rate": state.best_success_rate, "best_epoch": state.best_epoch,
        "last_success_rate": state.last_success_rate, "last_epoch": state.last_eval_epoch,
        "epochs_completed": state.epoch, "steps": state.step,
        "wall_time_s": wall_s,
        "parameters_total": total, "parameters_trainable": trainable,
        "eval_episodes": cfg.eval.episodes,
        "eval_seeds": [cfg.eval.seed_start, cfg.eval.seed_start + cfg.eval.episodes - 1],
        "train_seed_start": d.train_seed_start, "val_seed_start": d.val_seed_start,
        "seed": cfg.seed, "world_size": distributed.current().world_size,
        "run_dir": str(run.root), "videos": [str(p.relative_to(run.root)) for p in videos],
    }


class Timer:
    """``with timer: ...`` accumulates seconds in ``timer.seconds``."""

    def __init__(self) -> None:
        self.seconds = 0.0

    def __enter__(self) -> Timer:
        self._t = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.seconds += time.perf_counter() - self._t
