"""Plain dataclass schemas for every configurable part, plus the one hydra registration.

Library code takes these dataclasses (never ``DictConfig``), so it is importable and
testable without hydra. Recipes call :func:`register_configs` before ``@hydra.main``
and convert once with ``OmegaConf.to_object``. Every field is consumed somewhere:
a field nobody reads is a bug (see tests).

One module per section, each importing only the ones below it:

* :mod:`~lift3d_rl.config.env`, :mod:`~lift3d_rl.config.policy`,
  :mod:`~lift3d_rl.config.data`, :mod:`~lift3d_rl.config.evaluation`: the sections;
* :mod:`~lift3d_rl.config.train`: what every training run shares, and :class:`BCConfig`;
* :mod:`~lift3d_rl.config.offline`, :mod:`~lift3d_rl.config.checkpoint_eval`,
  :mod:`~lift3d_rl.config.stage1`: the other recipes' schemas;
  :mod:`~lift3d_rl.config.upgrade`: saved configs of older runs;
* :mod:`~lift3d_rl.config.store`: :func:`register_configs` (hydra's ConfigStore and the
  output-dir resolver).
"""

from __future__ import annotations

from lift3d_rl.config.checkpoint_eval import EnvOverrides, EvalRunConfig
from lift3d_rl.config.data import CollectConfig, DataConfig
from lift3d_rl.config.env import EnvConfig, ResolvedEnvConfig
from lift3d_rl.config.evaluation import (
    CameraShiftConfig,
    DepthNoiseConfig,
    DistractorConfig,
    EvalConfig,
    LayoutConfig,
    LightingConfig,
    PerturbConfig,
)
from lift3d_rl.config.offline import OfflineBCConfig
from lift3d_rl.config.policy import (
    DiffusionConfig,
    EncoderConfig,
    HeadConfig,
    LoRAConfig,
    PolicyConfig,
)
from lift3d_rl.config.stage1 import (
    AffordanceConfig,
    FramesConfig,
    MAEEvalConfig,
    MAEModelConfig,
    PretrainConfig,
)
from lift3d_rl.config.store import (
    OUTPUT_DIR_RESOLVER,
    SCHEMAS,
    hydra_output_dir,
    register_configs,
)
from lift3d_rl.config.train import (
    AugmentConfig,
    BCConfig,
    LoggerConfig,
    OptimConfig,
    RunConfig,
)
from lift3d_rl.config.upgrade import upgrade_config_dict

__all__ = [
    "OUTPUT_DIR_RESOLVER",
    "SCHEMAS",
    "AffordanceConfig",
    "AugmentConfig",
    "BCConfig",
    "CameraShiftConfig",
    "CollectConfig",
    "DataConfig",
    "DepthNoiseConfig",
    "DiffusionConfig",
    "DistractorConfig",
    "EncoderConfig",
    "EnvConfig",
    "EnvOverrides",
    "EvalConfig",
    "EvalRunConfig",
    "FramesConfig",
    "HeadConfig",
    "LayoutConfig",
    "LightingConfig",
    "LoRAConfig",
    "LoggerConfig",
    "MAEEvalConfig",
    "MAEModelConfig",
    "OfflineBCConfig",
    "OptimConfig",
    "PerturbConfig",
    "PolicyConfig",
    "PretrainConfig",
    "ResolvedEnvConfig",
    "RunConfig",
    "hydra_output_dir",
    "register_configs",
    "upgrade_config_dict",
]
