"""Where and how the training step runs: device, bf16 autocast, ``torch.compile``.

``device=cuda`` puts the policy and the demonstrations (moved once, not per batch) on the
GPU; under ``torchrun`` ``cuda`` means ``cuda:LOCAL_RANK`` (:func:`distributed.init_distributed`
sets the current device). ``precision=bf16`` runs the forward pass and the loss under
``torch.autocast(bfloat16)`` with fp32 weights and Adam state (no loss scaling needed);
it works on CPU too. ``compile=true`` compiles each module of the policy chain in place
(``nn.Module.compile``), so parameter names and checkpoints are unchanged.
``compile_mode`` picks inductor's mode: ``"default"``; ``"reduce-overhead"``, the
CUDA-graph mode (each fixed-shape forward and backward of the training step, and the
batched evaluation call, is captured once and replayed as one graph launch; on CPU it
compiles as ``"default"``); ``"max-autotune"`` (CUDA graphs + kernel autotuning) or
``"max-autotune-no-cudagraphs"``. In the CUDA-graph modes the training batches keep one
shape (the epoch's trailing partial batch is dropped, :func:`static_batches`).

The device itself is :func:`lift3d_rl.runs.device.resolve_device`'s.

Examples:
    >>> with autocast(torch.device("cpu"), "bf16"):
    ...     (torch.ones(2, 2) @ torch.ones(2, 2)).dtype
    torch.bfloat16
"""

from __future__ import annotations

import contextlib

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential

PRECISIONS = ("fp32", "bf16")
COMPILE_MODES = ("default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")
CUDA_GRAPH_MODES = ("reduce-overhead", "max-autotune")


def autocast(device: torch.device, precision: str) -> contextlib.AbstractContextManager:
    """``torch.autocast(device.type, bfloat16)`` for ``"bf16"``, a no-op for ``"fp32"``.

    Raises:
        ValueError: an unknown precision, naming the choices.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r}; expected one of {PRECISIONS}")
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)


def policy_device(policy: torch.nn.Module) -> torch.device | None:
    """The device of the policy's first parameter or buffer (``None`` if it has none)."""
    for t in (*policy.parameters(), *policy.buffers()):
        return t.device
    return None


def static_batches(cfg) -> bool:
    """True when every training batch must have the same shape (a CUDA-graph compile mode:
    a trailing partial batch would capture, and keep, a graph of its own)."""
    return bool(getattr(cfg, "compile", False)) and (
        getattr(cfg, "compile_mode", "default") in CUDA_GRAPH_MODES)


def compile_policy(policy: TensorDictModuleBase, mode: str = "default", **kwargs) -> int:
    """``nn.Module.compile(mode=mode, **kwargs)`` on the module of every ``TensorDictModule``
    in ``policy``.

    In place, so ``state_dict`` keys (checkpoints) do not change; the TensorDict plumbing
    between modules stays eager. A CUDA-graph mode compiles with static shapes
    (``dynamic=False``: one graph per batch shape, training's and evaluation's). Returns
    how many modules were compiled.

    Raises:
        ValueError: an unknown ``mode``, naming the choices.
    """
    if mode not in COMPILE_MODES:
        raise ValueError(f"unknown compile_mode {mode!r}; expected one of {list(COMPILE_MODES)}")
    if mode != "default":
        kwargs["mode"] = mode
    if mode in CUDA_GRAPH_MODES:
        kwargs.setdefault("dynamic", False)
    n = 0
    for m in policy.modules():
        if (isinstance(m, TensorDictModule) and not isinstance(m, TensorDictSequential)
                and isinstance(m.module, torch.nn.Module)):
            m.module.compile(**kwargs)
            n += 1
    return n
