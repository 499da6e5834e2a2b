"""Assemble a policy: encoder (registry) -> head, as a ``TensorDictSequential``.

The chain reads the encoder's observation keys (e.g. ``point_cloud``) plus ``robot_state``
and writes ``action`` (raw linear output). Intermediates live under the ``"policy"``
namespace (:data:`lift3d_rl.keys.EMBEDDING`, ``TOKENS``, ``CENTERS``) and are dropped from
the output with ``selected_out_keys=[ACTION]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn

from lift3d_rl.config import EnvConfig, PolicyConfig
from lift3d_rl.console import say
from lift3d_rl.envs.instructions import task_instructions
from lift3d_rl.envs.suite import EnvSpecs
from lift3d_rl.keys import ACTION, EMBEDDING, ROBOT_STATE
from lift3d_rl.models.conditioning import conditioned_modules, conditioning_problems
from lift3d_rl.models.diffusion import make_diffusion_policy
from lift3d_rl.models.encoders import Encoder, build_encoder
from lift3d_rl.models.heads import build_head


def count_parameters(module: nn.Module) -> tuple[int, int]:
    """Return ``(trainable, total)`` parameter counts of ``module`` (shared tensors once)."""
    seen: set[int] = set()
    trainable = total = 0
    for p in module.parameters():
        if id(p) in seen:
            continue
        seen.add(id(p))
        total += p.numel()
        if p.requires_grad:
            trainable += p.numel()
    return trainable, total


@runtime_checkable
class _ChainedEncoder(Protocol):
    """An encoder that offers its own TensorDict chain (Lift3D: tokenizer, then ViT)."""

    def td_modules(self) -> list[TensorDictModule]: ...


def _encoder_modules(encoder: Encoder) -> list[TensorDictModule]:
    """The encoder as TensorDictModules: its own chain if it offers one, else one module."""
    if isinstance(encoder, _ChainedEncoder):
        return list(encoder.td_modules())
    return [TensorDictModule(encoder, in_keys=list(encoder.in_keys), out_keys=[EMBEDDING])]


POLICIES = ("feedforward", "diffusion")


def _report(cfg: PolicyConfig, policy: nn.Module, head_name: str) -> None:
    trainable, total = count_parameters(policy)
    # once: logged when logging is configured (hydra), else printed
    say(f"policy {cfg.encoder.name}+{head_name}: "
        f"{trainable:,} trainable / {total:,} total parameters")


def make_policy(
    cfg: PolicyConfig, env_cfg: EnvConfig, *, action_dim: int, state_dim: int,
    tasks: Sequence[str] | None = None,
) -> TensorDictModuleBase:
    """Build encoder + head as a TensorDict chain ending in ``action``.

    The sizes come from the env's specs (:func:`make_policy_for_env`,
    :func:`lift3d_rl.envs.env_specs`), never from suite defaults. ``cfg.name ==
    "diffusion"`` builds a diffusion policy over action chunks instead
    (:func:`lift3d_rl.models.diffusion.make_diffusion_policy`; DP3 with the ``dp3_encoder``).

    Args:
        cfg: policy config (``cfg.encoder.name`` picks the encoder registry entry).
        env_cfg: the environment config (crop box, number of points, ...); ``None``
            fields take the suite's defaults for the task.
        action_dim: action size (``env.action_spec.shape[-1]``: 4 MetaWorld, 24-30 Adroit).
        state_dim: robot-state size (``robot_state`` spec), used when
            ``cfg.use_robot_state``.
        tasks: the training tasks (``env.task``, in order); a conditioned policy
            (``cfg.conditioning``, :mod:`lift3d_rl.models.conditioning`) embeds their
            instructions. ``None``: ``env_cfg.task``.

    Returns:
        ``TensorDictSequential`` reading ``encoder.in_keys`` (+ ``robot_state``) and
        returning only ``action`` (``(*B, action_dim)`` float32). The encoder and head are
        reachable as ``policy.encoder`` and ``policy.head`` (plain ``nn.Module``).

    Warning:
        Like every TorchRL module, the policy writes ``action`` *into* the TensorDict it is
        called on. On a demonstration batch (:func:`lift3d_rl.data.load_demos`) that
        overwrites the demonstrated ``action``: ``mse(policy(batch)["action"],
        batch["action"])`` is exactly 0. Train with :func:`lift3d_rl.training.make_loss`
        (TorchRL's ``BCLoss``, which runs the policy on a copy), or call the policy on
        ``batch.exclude("action")``. It never reads ``privileged_state``.
    """
    _check_sizes_and_name(cfg, action_dim, state_dim)
    encoder = build_encoder(cfg.encoder, env_cfg)
    if cfg.name == "diffusion":
        chunked = make_diffusion_policy(encoder, cfg.diffusion, action_dim=action_dim,
                                        state_dim=state_dim if cfg.use_robot_state else 0)
        _report(cfg, chunked, "diffusion_unet")
        return chunked
    policy = _feedforward_policy(cfg, env_cfg, encoder, action_dim=action_dim,
                                 state_dim=state_dim, tasks=tasks)
    _report(cfg, policy, cfg.head.name)
    return policy


def _check_sizes_and_name(cfg: PolicyConfig, action_dim: int, state_dim: int) -> None:
    """A known policy name, sizes of at least 1, and a conditioning that can be built."""
    if cfg.name not in POLICIES:
        raise ValueError(f"unknown policy {cfg.name!r}; expected one of {list(POLICIES)} "
                         "(set policy.name=...)")
    if action_dim < 1 or (cfg.use_robot_state and state_dim < 1):
        raise ValueError(
            f"action_dim ({action_dim}) must be >= 1 and, with policy.use_robot_state, "
            f"state_dim ({state_dim}) too; read them from the env's specs (env_specs)"
        )
    if getattr(cfg, "conditioning", "none") != "none":
        if conditioning_problems(cfg):
            raise ValueError("; ".join(conditioning_problems(cfg)))


def _feedforward_policy(cfg: PolicyConfig, env_cfg: EnvConfig, encoder: Any, *,
                        action_dim: int, state_dim: int,
                        tasks: Sequence[str] | None) -> TensorDictSequential:
    """Encoder (conditioned on the task's instruction, if asked) + head -> ``action``."""
    modules, embed_dim = _encoder_modules(encoder), encoder.embed_dim
    if getattr(cfg, "conditioning", "none") != "none":
        names = [env_cfg.task] if tasks is None else [str(t) for t in tasks]
        modules, embed_dim, _ = conditioned_modules(
            cfg, encoder, modules, tasks=names,
            instructions=task_instructions(env_cfg.suite, names))
    head_state_dim = state_dim if cfg.use_robot_state else 0
    head = build_head(cfg.head, embed_dim, action_dim, state_dim=head_state_dim)
    head_in_keys = [EMBEDDING, ROBOT_STATE] if cfg.use_robot_state else [EMBEDDING]
    policy = TensorDictSequential(
        *modules,
        TensorDictModule(head, in_keys=head_in_keys, out_keys=[ACTION]),
        selected_out_keys=[ACTION],
    )
    # Plain (unregistered) attributes for callers: optimiser groups, merge_lora, counts.
    # Bypassing nn.Module.__setattr__ keeps state_dict keys unique (no duplicate entries).
    object.__setattr__(policy, "encoder", encoder)
    object.__setattr__(policy, "head", head)
    return policy


def make_policy_for_env(cfg: PolicyConfig, env_cfg: EnvConfig, env: Any,
                        tasks: Sequence[str] | None = None) -> TensorDictModuleBase:
    """:func:`make_policy` with the action and robot-state sizes read from ``env``'s specs.

    Args:
        cfg: policy config.
        env_cfg: the env config ``env`` was built from.
        env: a TorchRL env (``action_spec`` and, with ``cfg.use_robot_state``, a
            ``robot_state`` entry in ``observation_spec``), or its
            :class:`~lift3d_rl.envs.EnvSpecs`.
        tasks: the training tasks (see :func:`make_policy`).
    """
    specs = env if isinstance(env, EnvSpecs) else EnvSpecs.from_env(env)
    if cfg.use_robot_state and specs.robot_state_shape is None:
        raise ValueError(
            f"the env has no {ROBOT_STATE!r} observation; set policy.use_robot_state=false"
        )
    return make_policy(cfg, env_cfg, action_dim=specs.action_dim, state_dim=specs.state_dim,
                       tasks=tasks)
