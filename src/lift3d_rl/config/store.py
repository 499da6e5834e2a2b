"""The one hydra registration every recipe makes: :func:`register_configs`.

It stores every schema in hydra's ConfigStore and registers the OmegaConf resolver the
recipes' ``hydra.run.dir`` uses (:func:`hydra_output_dir`), so a recipe calls one function
before ``@hydra.main``. hydra and omegaconf are imported inside it: the schemas stay
importable without them.
"""

from __future__ import annotations

from lift3d_rl.config.checkpoint_eval import EvalRunConfig
from lift3d_rl.config.data import CollectConfig
from lift3d_rl.config.offline import OfflineBCConfig
from lift3d_rl.config.stage1 import PretrainConfig
from lift3d_rl.config.train import BCConfig

AUTO = "auto"  # resume=auto: continue run_dir if it holds an unfinished run
OUTPUT_DIR_RESOLVER = "lift3d_output_dir"

# ConfigStore name -> schema; the recipes' YAML defaults lists name them
SCHEMAS: dict[str, type] = {
    "bc_schema": BCConfig,
    "collect_schema": CollectConfig,
    "pretrain_schema": PretrainConfig,
    "offline_schema": OfflineBCConfig,
    "eval_schema": EvalRunConfig,
}


def hydra_output_dir(run_dir: str | None, resume: str | None, default: str) -> str:
    """The directory a recipe's command writes to, hydra's own files included.

    The recipes' ``hydra.run.dir`` is ``${lift3d_output_dir:${run_dir},${resume},<default>}``,
    so hydra's ``.hydra/`` and log go where the run goes: ``resume=<dir>``, else
    ``run_dir=<dir>``, else the default ``runs/<exp_name>/<time>`` (nothing in the current
    directory unless it is the one named).

    Examples:
        >>> hydra_output_dir("out/run1", None, "runs/bc/2026")
        'out/run1'
        >>> hydra_output_dir(None, "runs/bc/old", "runs/bc/2026")
        'runs/bc/old'
        >>> hydra_output_dir(None, "auto", "runs/bc/2026")
        'runs/bc/2026'
    """
    if resume and resume != AUTO:
        return str(resume)
    return str(run_dir) if run_dir else str(default)


def register_configs() -> None:
    """Store every schema of :data:`SCHEMAS` in hydra's ConfigStore and register
    :func:`hydra_output_dir` as the ``lift3d_output_dir`` resolver (idempotent; imports
    hydra lazily). Every recipe calls it once, before ``@hydra.main``."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    cs = ConfigStore.instance()
    for name, node in SCHEMAS.items():
        cs.store(name=name, node=node)
    if not OmegaConf.has_resolver(OUTPUT_DIR_RESOLVER):
        OmegaConf.register_new_resolver(OUTPUT_DIR_RESOLVER, hydra_output_dir)
