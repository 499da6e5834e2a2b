"""Saved configs of older runs, read as today's: checkpoints and run directories store
configs as plain dicts, and a key that moved is moved back into place here."""

from __future__ import annotations

import dataclasses
from dataclasses import fields

from lift3d_rl.config.evaluation import PerturbConfig
from lift3d_rl.config.policy import LoRAConfig
from lift3d_rl.config.train import AugmentConfig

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
