"""Policy heads: embedding (+ robot state) -> raw action.

Three heads, picked by :attr:`lift3d_rl.config.HeadConfig.name`:

* ``"mlp"`` -- the MLP head the paper's text describes:
  ``[Linear -> ReLU (-> Dropout)] x len(hidden)`` then a final ``Linear`` to the action size.
* ``"bn_mlp"`` -- the head the official code trains (``PointCloudGuidedBatchNormMLP``), which
  produced the paper's tables (PKU-HMI-Lab/LIFT3D#7) and is the paper preset's: a
  ``BatchNorm1d`` on the input (so the robot state, in metres or radians, and the
  LayerNorm'd embedding reach the MLP on one scale), then the same MLP. Unlike the
  official code, the input BatchNorm starts at gamma = 1, beta = 0; the optional small
  init (``HeadConfig.output_init_scale``) scales the *final Linear*, which is what the
  official code meant to do.
* ``"ln_mlp"`` -- the same with a ``LayerNorm`` on the input instead of the BatchNorm
  (no batch statistics; an option against the BatchNorm head's overfitting).

All output the raw linear action (no squashing). Leading batch dimensions are arbitrary:
``(*B, D)`` in, ``(*B, action_dim)`` out, so a single env step (``batch_size=[]``) works.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from lift3d_rl.config import HeadConfig


def _mlp(in_dim: int, hidden: Sequence[int], out_dim: int, dropout: float,
         output_init_scale: float | None = None) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = in_dim
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        width = h
    last = nn.Linear(width, out_dim)
    if output_init_scale is not None:
        with torch.no_grad():
            last.weight.mul_(output_init_scale)
            last.bias.mul_(output_init_scale)
    layers.append(last)
    return nn.Sequential(*layers)


class MLPHead(nn.Module):
    """MLP on ``concat(embedding, robot_state)``.

    Args:
        embed_dim: size of the encoder embedding.
        out_dim: action size (from the env's action spec).
        state_dim: size of the robot state; 0 means the head takes the embedding only.
        hidden: hidden widths (the paper's "three-layer MLP": ``[256, 256, 256]``).
        dropout: dropout after each hidden activation.
        output_init_scale: if not ``None``, multiply the final Linear's initial weight and
            bias by this factor (small initial actions).
    """

    def __init__(
        self,
        embed_dim: int,
        out_dim: int,
        *,
        state_dim: int = 0,
        hidden: Sequence[int] = (256, 256, 256),
        dropout: float = 0.0,
        output_init_scale: float | None = None,
    ) -> None:
        super().__init__()
        if embed_dim <= 0 or out_dim <= 0 or state_dim < 0:
            raise ValueError(
                f"bad head sizes: embed_dim={embed_dim}, out_dim={out_dim}, state_dim={state_dim}"
            )
        self.embed_dim = embed_dim
        self.state_dim = state_dim
        self.out_dim = out_dim
        self.in_dim = embed_dim + state_dim
        self.mlp = _mlp(self.in_dim, list(hidden), out_dim, dropout, output_init_scale)

    def _input(self, embedding: torch.Tensor, robot_state: torch.Tensor | None) -> torch.Tensor:
        if embedding.shape[-1] != self.embed_dim:
            raise ValueError(
                f"embedding has size {embedding.shape[-1]}; the head expects {self.embed_dim}"
            )
        if self.state_dim == 0:
            if robot_state is not None:
                raise ValueError("this head was built with state_dim=0 but got a robot state")
            return embedding
        if robot_state is None or robot_state.shape[-1] != self.state_dim:
            got = None if robot_state is None else tuple(robot_state.shape)
            raise ValueError(f"expected a robot state of size {self.state_dim}; got {got}")
        return torch.cat([embedding, robot_state.to(embedding.dtype)], dim=-1)

    def forward(
        self, embedding: torch.Tensor, robot_state: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Map ``(*B, embed_dim)`` (+ ``(*B, state_dim)``) to ``(*B, out_dim)``."""
        return self.mlp(self._input(embedding, robot_state))


class BatchNormMLPHead(MLPHead):
    """The official code's head: ``BatchNorm1d(in_dim)`` then the MLP of :class:`MLPHead`.

    The BatchNorm makes train-mode outputs depend on the batch (eval mode does not); a
    train-mode batch of one sample raises in torch. Arguments as :class:`MLPHead`.
    """

    def __init__(self, embed_dim: int, out_dim: int, **kwargs: Any) -> None:
        super().__init__(embed_dim, out_dim, **kwargs)
        self.input_norm = nn.BatchNorm1d(self.in_dim)  # gamma = 1, beta = 0 (torch default)

    def forward(
        self, embedding: torch.Tensor, robot_state: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Map ``(*B, embed_dim)`` (+ ``(*B, state_dim)``) to ``(*B, out_dim)``."""
        x = self._input(embedding, robot_state)
        lead = x.shape[:-1]
        x = self.input_norm(x.reshape(-1, self.in_dim))
        return self.mlp(x).reshape(*lead, self.out_dim)


class LayerNormMLPHead(MLPHead):
    """:class:`BatchNormMLPHead` with a ``LayerNorm(in_dim)`` in place of the BatchNorm.

    It puts the robot state and the embedding on one scale per sample, without batch
    statistics: train and eval mode compute the same function, and a batch of one works.
    (BatchNorm heads were reported to make point-cloud policies overfit.) Arguments as
    :class:`MLPHead`.
    """

    def __init__(self, embed_dim: int, out_dim: int, **kwargs: Any) -> None:
        super().__init__(embed_dim, out_dim, **kwargs)
        self.input_norm = nn.LayerNorm(self.in_dim)

    def forward(
        self, embedding: torch.Tensor, robot_state: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Map ``(*B, embed_dim)`` (+ ``(*B, state_dim)``) to ``(*B, out_dim)``."""
        return self.mlp(self.input_norm(self._input(embedding, robot_state)))


HEADS: dict[str, type[MLPHead]] = {
    "mlp": MLPHead, "bn_mlp": BatchNormMLPHead, "ln_mlp": LayerNormMLPHead,
}


def build_head(cfg: HeadConfig, embed_dim: int, out_dim: int, *, state_dim: int = 0) -> MLPHead:
    """Build the head named ``cfg.name``.

    Args:
        cfg: head section of the policy config.
        embed_dim: encoder embedding size.
        out_dim: action size.
        state_dim: robot-state size concatenated to the embedding (0 = none).

    Raises:
        ValueError: unknown head name (the message lists the valid names).
    """
    if cfg.name not in HEADS:
        raise ValueError(
            f"unknown head {cfg.name!r}; expected one of {sorted(HEADS)} (set policy.head.name=...)"
        )
    return HEADS[cfg.name](
        embed_dim,
        out_dim,
        state_dim=state_dim,
        hidden=list(cfg.hidden),
        dropout=cfg.dropout,
        output_init_scale=cfg.output_init_scale,
    )
