"""The ``torch.device`` a setting names (``cpu``, ``cuda``, ``cuda:N``), for every loader.

Training (``device=``), checkpoint evaluation and deployment (``load_policy(device=...)``)
read the same setting the same way, and refuse a CUDA device torch cannot see the same way.

Examples:
    >>> resolve_device("cpu")
    device(type='cpu')
"""

from __future__ import annotations

import torch

__all__ = ["resolve_device"]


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
