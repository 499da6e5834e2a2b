"""Run checkpoints: a policy's and optimizer's state, a plain-dict config, counters, RNG.

The file format itself (plain containers, atomic writes, the sha256 ``"integrity"`` entry
and its check) lives in :mod:`lift3d_rl.weights`, below both models and training; this
module adds what a *run* stores and what kind of file a loaded one is
(:func:`stage1_problem`). Training writes these files (and checks a resumed run against
one, :mod:`lift3d_rl.training.resume_checks`); evaluation, reporting and deployment read them.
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

from lift3d_rl.config import upgrade_config_dict
from lift3d_rl.weights import (
    FORMAT_VERSION,
    INTEGRITY_KEY,
    CheckpointMismatchError,
    load_torch_file,
    short_list,
    verify_payload,
    write_checkpoint,
)

# checkpoint entry of an offline run: its recording's setup (RecordingSetup.to_dict)
DEPLOYMENT = "deployment"


def get_rng_state() -> dict[str, Any]:
    """Python, numpy and torch (CPU, and CUDA if initialised) RNG states as plain data."""
    np_state: Any = np.random.get_state()  # the legacy tuple (the stubs say dict)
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


def save_checkpoint(
    path: str | os.PathLike,
    *,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler | None,
    config: Mapping[str, Any],
    counters: Mapping[str, Any],
    rng_state: Mapping[str, Any] | None = None,
    extras: Mapping[str, Any] | None = None,
) -> Path:
    """Write a checkpoint of plain containers atomically, with its sha256 digest.

    Args:
        path: destination ``.pt`` file.
        model: the policy; its ``state_dict`` is stored.
        optimizer: its ``state_dict`` is stored.
        scheduler: its ``state_dict`` is stored when given.
        config: the resolved run config as a plain dict (``dataclasses.asdict``).
        counters: epoch, step, best success rate, metric history, ... (plain data).
        rng_state: RNG states; defaults to the current ones (:func:`get_rng_state`).
        extras: more top-level entries of plain data (covered by the digest), e.g. an
            offline run's recording setup (``"deployment"``); they may not replace the
            entries above.

    Returns:
        The written path.

    Raises:
        NonFiniteWeightsError: the model holds NaN/inf weights (nothing is written; an
            earlier checkpoint at ``path`` stays as it was).
        DiskFullError: not enough space (checked first), or the disk filled up while
            writing; no partial file is left and an earlier checkpoint stays intact.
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
    clash = sorted(set(extras or {}) & (set(payload) | {INTEGRITY_KEY}))
    if clash:
        raise ValueError(f"checkpoint extras may not replace the entries {clash}")
    payload.update(extras or {})
    return write_checkpoint(payload, path)


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read and verify a checkpoint written by :func:`save_checkpoint` (``weights_only``).

    The stored sha256 digest is recomputed and every model weight must be finite; the
    stored config is returned in today's layout (:func:`~lift3d_rl.config.upgrade_config_dict`).
    Checkpoints of format 1 (before digests) load with a warning that they are unverified.

    Raises:
        FileNotFoundError: if the file does not exist.
        CheckpointCorruptedError: unreadable (truncated, garbage), digest mismatch,
            missing digest, or non-finite weights.
        CheckpointMismatchError: if it is not a lift3d_rl checkpoint, or a newer format.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    payload = load_torch_file(path)
    if not isinstance(payload, dict) or "format_version" not in payload:
        raise CheckpointMismatchError(
            f"{path} is not a lift3d_rl checkpoint: it holds {_describe(payload)}, not the "
            "entries a run writes (format_version, model, config, counters, integrity). Pass "
            "a lift3d_rl run directory or its checkpoints/best.pt; a bare state dict of "
            "encoder weights goes to a BC run as policy.encoder.checkpoint=<file>")
    verify_payload(payload, path)
    if isinstance(payload.get("config"), dict):  # saved by an older version: today's keys
        payload["config"] = upgrade_config_dict(payload["config"])
    return payload


def _describe(obj: Any) -> str:
    """What a loaded file holds, in a few words (for messages)."""
    if isinstance(obj, Mapping):
        tensors = sum(torch.is_tensor(v) for v in obj.values())
        names = short_list(sorted(str(k) for k in obj), 4)
        if obj and tensors == len(obj):
            return f"a bare state dict of {tensors} tensors ({names})"
        return f"a dict with the entries {names}"
    return f"a {type(obj).__name__}"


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
            parts.append(f"missing in checkpoint ({len(missing)}): {short_list(missing)}")
        if unexpected:
            parts.append(f"unexpected in checkpoint ({len(unexpected)}): {short_list(unexpected)}")
        if shapes:
            parts.append(f"shape mismatch ({len(shapes)}): {short_list(shapes)}")
        raise CheckpointMismatchError(
            "the checkpoint was made for another architecture; build the policy with the "
            "checkpoint's config (its 'policy' section). " + "; ".join(parts)
        )
    model.load_state_dict(state, strict=True)




def _is_stage1(payload: Any) -> bool:
    meta = payload.get("meta") if isinstance(payload, dict) else None
    if isinstance(meta, dict) and meta.get("format") == "lift3d_rl.mae_encoder":
        return True
    config = payload.get("config") if isinstance(payload, dict) else None
    return isinstance(config, dict) and "frames" in config and "mae" in config


def stage1_problem(payload: Any, path: str | os.PathLike, use: str) -> str | None:
    """Why ``payload`` (a loaded checkpoint) cannot be ``use``d, if it is a stage-1 file.

    Args:
        payload: what :func:`load_checkpoint` returned.
        path: the file (or run directory) given.
        use: what it was given for ("evaluated", "resumed as a BC run").
    """
    if not _is_stage1(payload):
        return None
    p = Path(path)
    run = p.parent.parent if p.suffix == ".pt" else p
    encoder = run / "checkpoints" / "encoder.pt"
    if p.name == "encoder.pt":
        encoder = p
    return (f"{path} is a stage-1 (MAE pretraining) checkpoint, not a stage-2 policy: it "
            f"cannot be {use}. Use its encoder in a BC run: "
            f"policy.encoder.checkpoint={encoder}")
