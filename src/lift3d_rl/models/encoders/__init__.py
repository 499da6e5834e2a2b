"""Registry of observation encoders.

Each entry maps a name to ``"module:function"``; the function has the signature
``build(cfg: EncoderConfig, env_cfg: EnvConfig) -> Encoder`` where ``Encoder`` is an
``nn.Module`` with

* ``in_keys: list[NestedKey]`` -- the observation keys it reads (e.g. ``[POINT_CLOUD]``
  or ``[PIXELS]``), passed positionally to ``forward`` in that order;
* ``embed_dim: int`` -- the size of the embedding ``forward`` returns, shape ``(B, embed_dim)``.

Entries are imported only when built (no import side effects, no heavy imports at
package import). A new encoder is one new module plus one line here.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from lift3d_rl.envs.suite import resolve_env_config

if TYPE_CHECKING:
    from tensordict import NestedKey

    from lift3d_rl.config import EncoderConfig, EnvConfig

ENCODERS: dict[str, str] = {
    "lift3d": "lift3d_rl.models.encoders.lift3d:build",
    "pointnet": "lift3d_rl.models.encoders.pointnet:build",
    "pointnet_lite": "lift3d_rl.models.encoders.pointnet_lite:build",
    "pointnet2": "lift3d_rl.models.encoders.pointnet2:build",
    "dp3_encoder": "lift3d_rl.models.encoders.dp3:build",
    "image_vit": "lift3d_rl.models.encoders.image:build_vit",
    "r3m": "lift3d_rl.models.encoders.image:build_r3m",
    "vc1": "lift3d_rl.models.encoders.image:build_vc1",
}


@runtime_checkable
class Encoder(Protocol):
    """The contract above as a type: ``isinstance(module, Encoder)`` checks that a module
    has ``in_keys`` and ``embed_dim`` (and tells a type checker their types)."""

    in_keys: list[NestedKey]
    embed_dim: int


def build_encoder(cfg: EncoderConfig, env_cfg: EnvConfig) -> Any:
    """Build the encoder named ``cfg.name`` (``None`` env fields: the suite's defaults).

    Raises:
        ValueError: if the name is not registered (the message lists the valid names).
    """
    if cfg.name not in ENCODERS:
        raise ValueError(
            f"unknown encoder {cfg.name!r}; expected one of {sorted(ENCODERS)} "
            "(set policy.encoder.name=...)"
        )
    module_name, fn_name = ENCODERS[cfg.name].split(":")
    fn = getattr(importlib.import_module(module_name), fn_name)
    return fn(cfg, resolve_env_config(env_cfg))
