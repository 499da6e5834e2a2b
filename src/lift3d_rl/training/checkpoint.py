"""Checkpoints as plain containers: state dicts, a plain-dict config, counters, RNG states.

Nothing is pickled: the file is written with ``torch.save`` of dicts, lists, tensors and
numbers, and read back with ``torch.load(weights_only=True)``. Files are written to a
temporary path in the same directory and renamed, so an interrupted save never leaves a
truncated checkpoint behind.
"""

from __future__ import annotations

import contextlib
import os
import random
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lift3d_rl.atomic import atomic_path

FORMAT_VERSION = 1

# Config entries that may differ between an interrupted run and its resumption: they
# change where/how long/how visibly the run goes, not what it computes.
RESUMABLE_KEYS: tuple[str, ...] = (
    "resume",
    "overwrite",
    "run_dir",
    "optim.max_steps",
    "checkpoint_every_steps",
    "logger",
    "eval.num_envs",
    "eval.parallel",
    "eval.mode",
    "eval.videos",
    "data.root",
    "data.collect_if_missing",
    "device",
    "env.device",
    "torch_threads",
    "eval.torch_threads",
)


class CheckpointMismatchError(ValueError):
    """A checkpoint does not fit the config or model it is loaded into."""


def get_rng_state() -> dict[str, Any]:
    """Python, numpy and torch (CPU, and CUDA if initialised) RNG states as plain data."""
    np_state = np.random.get_state()
    state: dict[str, Any] = {
        "python": _to_plain(random.getstate()),
        "numpy": {
            "name": np_state[0],
            "keys": torch.from_numpy(np_state[1].astype(np.int64)),
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: Mapping[str, Any]) -> None:
    """Restore what :func:`get_rng_state` returned."""
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = state["numpy"]
    np.random.set_state(
        (n["name"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
         n["cached_gaussian"])
    )
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


@contextlib.contextmanager
def preserve_rng() -> Iterator[None]:
    """Run a block (evaluation, validation) without disturbing the training RNG streams."""
    state = get_rng_state()
    try:
        yield
    finally:
        set_rng_state(state)


def _to_plain(x: Any) -> Any:
    if isinstance(x, tuple | list):
        return [_to_plain(v) for v in x]
    return x


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save`` to a temporary file next to ``path``, then rename it into place."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
    return Path(path)


def save_checkpoint(
    path: str | os.PathLike,
    *,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler | None,
    config: Mapping[str, Any],
    counters: Mapping[str, Any],
    rng_state: Mapping[str, Any] | None = None,
) -> Path:
    """Write a checkpoint of plain containers atomically.

    Args:
        path: destination ``.pt`` file.
        model: the policy; its ``state_dict`` is stored.
        optimizer: its ``state_dict`` is stored.
        scheduler: its ``state_dict`` is stored when given.
        config: the resolved run config as a plain dict (``dataclasses.asdict``).
        counters: epoch, step, best success rate, metric history, ... (plain data).
        rng_state: RNG states; defaults to the current ones (:func:`get_rng_state`).

    Returns:
        The written path.
    """
    payload = {
        "format_version": FORMAT_VERSION,
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict() if scheduler is not None else None,
        "config": dict(config),
        "counters": dict(counters),
        "rng": dict(rng_state) if rng_state is not None else get_rng_state(),
    }
    return atomic_torch_save(payload, path)


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint` (``weights_only=True``).

    Raises:
        FileNotFoundError: if the file does not exist.
        CheckpointMismatchError: if it is not a lift3d_rl checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    payload = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(payload, dict) or "format_version" not in payload:
        raise CheckpointMismatchError(f"{path} is not a lift3d_rl checkpoint")
    return payload


def flatten_config(cfg: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"optim": {"lr": 1e-3}} -> {"optim.lr": 1e-3}`` (lists are leaves)."""
    out: dict[str, Any] = {}
    for k, v in cfg.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_config(v, prefix=f"{name}."))
        else:
            out[name] = v
    return out


def config_differences(
    saved: Mapping[str, Any], current: Mapping[str, Any], ignore: tuple[str, ...] = RESUMABLE_KEYS
) -> dict[str, tuple[Any, Any]]:
    """Config entries that differ, ``{key: (saved, current)}``, skipping ``ignore`` prefixes."""
    a, b = flatten_config(saved), flatten_config(current)

    def ignored(key: str) -> bool:
        return any(key == p or key.startswith(p + ".") for p in ignore)

    keys = sorted(k for k in set(a) | set(b) if not ignored(k))
    missing = "<missing>"
    return {k: (a.get(k, missing), b.get(k, missing)) for k in keys
            if a.get(k, missing) != b.get(k, missing)}


def check_config_matches(saved: Mapping[str, Any], current: Mapping[str, Any]) -> None:
    """Raise if ``current`` changes anything but :data:`RESUMABLE_KEYS` of ``saved``.

    Raises:
        CheckpointMismatchError: listing each differing key with both values.
    """
    diff = config_differences(saved, current)
    if diff:
        lines = "\n".join(f"  {k}: checkpoint={a!r} config={b!r}" for k, (a, b) in diff.items())
        raise CheckpointMismatchError(
            "the config differs from the checkpoint's; resume with the same settings "
            f"(only {', '.join(RESUMABLE_KEYS)} may change):\n{lines}"
        )


def load_model_state(model: torch.nn.Module, state: Mapping[str, torch.Tensor]) -> None:
    """Load a policy state dict strictly, naming every key that differs.

    Raises:
        CheckpointMismatchError: on missing/unexpected keys or shape mismatches (the
            checkpoint comes from another architecture or config).
    """
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = sorted(
        f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
        for k in set(own) & set(state)
        if tuple(own[k].shape) != tuple(state[k].shape)
    )
    if missing or unexpected or shapes:
        parts = []
        if missing:
            parts.append(f"missing in checkpoint ({len(missing)}): {_head(missing)}")
        if unexpected:
            parts.append(f"unexpected in checkpoint ({len(unexpected)}): {_head(unexpected)}")
        if shapes:
            parts.append(f"shape mismatch ({len(shapes)}): {_head(shapes)}")
        raise CheckpointMismatchError(
            "the checkpoint was made for another architecture; build the policy with the "
            "checkpoint's config (its 'policy' section). " + "; ".join(parts)
        )
    model.load_state_dict(state, strict=True)


def _head(items: list[str], n: int = 8) -> str:
    shown = ", ".join(items[:n])
    return shown + (f", ... (+{len(items) - n} more)" if len(items) > n else "")
