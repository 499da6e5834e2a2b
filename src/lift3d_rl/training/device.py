"""Where and how the training step runs: device, bf16 autocast, ``torch.compile``.

``device=cuda`` puts the policy and the demonstrations (moved once, not per batch) on the
GPU; under ``torchrun`` ``cuda`` means ``cuda:LOCAL_RANK`` (:func:`distributed.init_distributed`
sets the current device). ``precision=bf16`` runs the forward pass and the loss under
``torch.autocast(bfloat16)`` with fp32 weights and Adam state (no loss scaling needed);
it works on CPU too. ``compile=true`` compiles each module of the policy chain in place
(``nn.Module.compile``), so parameter names and checkpoints are unchanged.

Examples:
    >>> resolve_device("cpu")
    device(type='cpu')
    >>> with autocast(torch.device("cpu"), "bf16"):
    ...     (torch.ones(2, 2) @ torch.ones(2, 2)).dtype
    torch.bfloat16
"""

from __future__ import annotations

import contextlib

import torch
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential

PRECISIONS = ("fp32", "bf16")


def resolve_device(device: str) -> torch.device:
    """The ``torch.device`` of ``cfg.device`` (``cpu``, ``cuda``, ``cuda:N``).

    Raises:
        RuntimeError: CUDA asked for but not available, naming ``device=cpu``.
    """
    dev = torch.device(device)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise RuntimeError(f"device={device} but torch sees no CUDA GPU (torch "
                               f"{torch.__version__}, CUDA build {torch.version.cuda}); "
                               "run with device=cpu")
        if dev.index is None:
            dev = torch.device("cuda", torch.cuda.current_device())
    return dev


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


def compile_policy(policy: TensorDictModuleBase, **kwargs) -> int:
    """``nn.Module.compile(**kwargs)`` on the module of every ``TensorDictModule`` in ``policy``.

    In place, so ``state_dict`` keys (checkpoints) do not change; the TensorDict plumbing
    between modules stays eager. Returns how many modules were compiled.
    """
    n = 0
    for m in policy.modules():
        if (isinstance(m, TensorDictModule) and not isinstance(m, TensorDictSequential)
                and isinstance(m.module, torch.nn.Module)):
            m.module.compile(**kwargs)
            n += 1
    return n
