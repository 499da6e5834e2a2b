"""A checkpoint's saved config (a plain dict) as the config dataclass it was made from.

A checkpoint stores its run's config as plain data (``dataclasses.asdict``); every reader
(resume, evaluation, deployment) turns it back into a typed config the same way: upgraded
to today's layout (:func:`~lift3d_rl.config.upgrade_config_dict`), then type-checked by
omegaconf against the schema. A rebuilt policy takes its weights from the checkpoint, so
:func:`without_weight_sources` switches off the encoder's own weight sources.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

from lift3d_rl.config import BCConfig, OfflineBCConfig, upgrade_config_dict

__all__ = ["as_offline_config", "bc_config_from_dict", "offline_config_from_dict",
           "without_weight_sources"]

_C = TypeVar("_C", bound=BCConfig)


def bc_config_from_dict(d: dict[str, Any]) -> BCConfig:
    """A :class:`BCConfig` from a checkpoint's plain-dict config (type-checked by omegaconf)."""
    from omegaconf import OmegaConf

    return OmegaConf.to_object(
        OmegaConf.merge(OmegaConf.structured(BCConfig), upgrade_config_dict(d)))


def offline_config_from_dict(d: dict[str, Any]) -> OfflineBCConfig:
    """An :class:`OfflineBCConfig` from a checkpoint's plain-dict config (type-checked)."""
    from omegaconf import OmegaConf

    return as_offline_config(
        OmegaConf.merge(OmegaConf.structured(OfflineBCConfig), upgrade_config_dict(d)))


def as_offline_config(cfg: Any) -> OfflineBCConfig:
    """An :class:`OfflineBCConfig` from itself or a ``DictConfig`` of ``offline_schema``.

    Raises:
        TypeError: ``cfg`` is another config.
        ValueError: it names no ``dataset``.
    """
    if not isinstance(cfg, OfflineBCConfig):
        from omegaconf import OmegaConf

        cfg = OmegaConf.to_object(cfg)
        if not isinstance(cfg, OfflineBCConfig):
            raise TypeError(f"expected an OfflineBCConfig (compose with offline_schema); got "
                            f"{type(cfg).__name__}")
    if not cfg.dataset:
        raise ValueError("set dataset=<an imported dataset directory> (import one with python -m "
                         "lift3d_rl.data.lerobot.recordings or lift3d_rl.data.recordings.dp3_zarr)")
    return cfg


def without_weight_sources(cfg: _C) -> _C:
    """``cfg`` with ``policy.encoder.pretrained`` and ``.checkpoint`` switched off: the
    checkpoint holds every weight (a CLIP run needs no hub access, a stage-1 ``encoder.pt``
    need not exist)."""
    enc = dataclasses.replace(cfg.policy.encoder, pretrained=False, checkpoint=None)
    return dataclasses.replace(cfg, policy=dataclasses.replace(cfg.policy, encoder=enc))
