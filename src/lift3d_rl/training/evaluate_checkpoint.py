"""Evaluate a saved checkpoint (``recipes/eval_metaworld.py``)."""

from __future__ import annotations

import dataclasses
import functools
from datetime import datetime
from pathlib import Path
from typing import Any

from lift3d_rl.config import BCConfig, EvalConfig
from lift3d_rl.training.checkpoint import load_checkpoint, load_model_state
from lift3d_rl.training.evaluate import EnvFactory, eval_seeds, evaluate
from lift3d_rl.training.run import PolicyFactory, make_policy_default
from lift3d_rl.training.rundir import write_json_atomic
from lift3d_rl.training.video import record_videos


@dataclasses.dataclass
class EvalRunConfig:
    """Schema of ``recipes/conf/eval.yaml``."""

    checkpoint: str = "???"  # path to a ``last.pt`` / ``best.pt``
    eval: EvalConfig = dataclasses.field(default_factory=EvalConfig)
    device: str = "cpu"
    output: str | None = None  # JSON path; default <run dir>/eval/<ckpt>_<time>.json


def register_eval_config() -> None:
    """Store :class:`EvalRunConfig` as ``eval_schema`` in hydra's ConfigStore."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="eval_schema", node=EvalRunConfig)


def bc_config_from_dict(d: dict[str, Any]) -> BCConfig:
    """A :class:`BCConfig` from a checkpoint's plain-dict config (type-checked by omegaconf)."""
    from omegaconf import OmegaConf

    from lift3d_rl.config import upgrade_config_dict

    return OmegaConf.to_object(
        OmegaConf.merge(OmegaConf.structured(BCConfig), upgrade_config_dict(d)))


def evaluate_checkpoint(cfg: EvalRunConfig, *, env_factory: EnvFactory | None = None,
                        policy_factory: PolicyFactory | None = None) -> dict[str, Any]:
    """Rebuild the checkpoint's policy, evaluate it with ``cfg.eval``, write the JSON.

    Returns:
        The evaluation metrics, ``episodes`` (per-seed records), ``checkpoint`` and
        ``counters`` (epoch/step at which it was saved).
    """
    from lift3d_rl.validate import check_eval_config

    path = Path(cfg.checkpoint)
    run_root = path.parent.parent
    out_dir = Path(cfg.output).parent if cfg.output else run_root / "eval"
    check_eval_config(cfg.eval, cfg.device, cfg.checkpoint, out_dir)
    payload = load_checkpoint(path)  # verifies the digest: a damaged file is refused
    bc_cfg = bc_config_from_dict(payload["config"])
    if policy_factory is None:  # sizes from the env's specs
        policy_factory = functools.partial(make_policy_default, env_factory=env_factory)
    policy = policy_factory(bc_cfg).to(cfg.device)
    load_model_state(policy, payload["model"])
    result = evaluate(policy, bc_cfg.env, cfg.eval, env_factory=env_factory)
    counters = payload["counters"]
    result |= {"checkpoint": str(path), "epoch": counters["epoch"], "step": counters["step"]}
    if cfg.eval.videos:
        videos = record_videos(policy, bc_cfg.env, eval_seeds(cfg.eval)[: cfg.eval.videos],
                               run_root / "eval" / "videos",
                               stop_on_success=cfg.eval.stop_on_success,
                               env_factory=env_factory)
        result["videos"] = [str(v) for v in videos]
    out = Path(cfg.output) if cfg.output else (
        run_root / "eval" / f"{path.stem}_{datetime.now():%Y-%m-%d_%H-%M-%S}.json")
    write_json_atomic(result, out)
    result["output"] = str(out)
    return result
