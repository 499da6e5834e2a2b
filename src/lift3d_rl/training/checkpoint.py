"""Checkpoints as plain containers: state dicts, a plain-dict config, counters, RNG states.

Nothing is pickled: the file is written with ``torch.save`` of dicts, lists, tensors and
numbers, and read back with ``torch.load(weights_only=True)``. Files are written to a
temporary path in the same directory and renamed, so an interrupted save (Ctrl-C, a full
disk) never leaves a truncated checkpoint behind.

Integrity: every checkpoint stores the sha256 of its whole content (each tensor's dtype,
shape and bytes, and every other entry; :func:`payload_digest`) under ``"integrity"``,
and :func:`load_checkpoint` recomputes it. A flipped byte in a weight tensor, a truncated
or garbage file, or non-finite weights raise one :class:`CheckpointCorruptedError` that
names the file and the checkpoints to use instead; nothing is loaded from it.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import random
import warnings
from collections import OrderedDict
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lift3d_rl.atomic import atomic_path
from lift3d_rl.disk import MB, check_free_space, disk_full_guard

FORMAT_VERSION = 2  # 2: adds the sha256 "integrity" entry (1 still loads, unverified)
INTEGRITY_KEY = "integrity"

# Config entries that may differ between an interrupted run and its resumption: they
# change where/how long/how visibly the run goes, not what it computes.
RESUMABLE_KEYS: tuple[str, ...] = (
    "resume",
    "overwrite",
    "run_dir",
    "optim.max_steps",
    "checkpoint_every_steps",
    "logger",
    "eval",  # the evaluation protocol may change; train() prints what changed
    "data.root",
    "data.collect_if_missing",
    "device",
    "env.device",
    "torch_threads",
    "eval.torch_threads",
    "compile",
)


class CheckpointMismatchError(ValueError):
    """A checkpoint does not fit the config or model it is loaded into."""


class CheckpointCorruptedError(RuntimeError):
    """A checkpoint file is damaged: unreadable, failing its digest, or non-finite weights."""


class NonFiniteWeightsError(RuntimeError):
    """A model with NaN/inf weights was about to be saved over a good checkpoint."""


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


def _tensors(obj: Any, prefix: str = "") -> Iterator[tuple[str, torch.Tensor]]:
    """``(dotted name, tensor)`` of every tensor in nested dicts/lists."""
    if torch.is_tensor(obj):
        yield prefix, obj
    elif isinstance(obj, Mapping):
        for k, v in obj.items():
            yield from _tensors(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            yield from _tensors(v, f"{prefix}.{i}" if prefix else str(i))


def _to_cpu(obj: Any) -> Any:
    if torch.is_tensor(obj):
        return obj.detach().cpu()
    if isinstance(obj, OrderedDict):  # a state dict: keep its type and ``_metadata``
        out = OrderedDict((k, _to_cpu(v)) for k, v in obj.items())
        if hasattr(obj, "_metadata"):
            out._metadata = obj._metadata  # type: ignore[attr-defined]
        return out
    if isinstance(obj, Mapping):
        return {k: _to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(_to_cpu(v) for v in obj)
    return obj


def _hash_into(h: Any, obj: Any) -> None:
    """Feed a canonical encoding of ``obj`` to ``h`` (type tags keep encodings distinct)."""
    if torch.is_tensor(obj):
        t = obj.detach().cpu().contiguous().reshape(-1)
        h.update(f"T{t.dtype}{tuple(obj.shape)}:".encode())
        h.update(t.view(torch.uint8).numpy().data)
    elif isinstance(obj, Mapping):
        h.update(f"D{len(obj)}:".encode())
        for k in sorted(obj, key=lambda k: (type(k).__name__, repr(k))):
            h.update(f"K{type(k).__name__}:{k!r}:".encode())
            _hash_into(h, obj[k])
    elif isinstance(obj, list | tuple):
        h.update(f"L{len(obj)}:".encode())
        for v in obj:
            _hash_into(h, v)
    else:
        h.update(f"V{type(obj).__name__}:{obj!r};".encode())


def payload_digest(payload: Mapping[str, Any]) -> str:
    """sha256 (hex) of everything in a checkpoint payload but its ``"integrity"`` entry."""
    h = hashlib.sha256()
    _hash_into(h, {k: v for k, v in payload.items() if k != INTEGRITY_KEY})
    return h.hexdigest()


def _all_finite(t: torch.Tensor) -> bool:
    # The sum propagates NaN/inf without allocating (10x cheaper than ``isfinite(t).all()``);
    # only when it is not finite (or a finite sum overflowed) is every element checked.
    return bool(torch.isfinite(t.sum())) or bool(torch.isfinite(t).all())


def nonfinite_tensors(state: Any) -> list[str]:
    """Names of the floating-point tensors in ``state`` holding a NaN or an infinity."""
    return [name for name, t in _tensors(state)
            if (t.is_floating_point() or t.is_complex()) and not _all_finite(t)]


def _nbytes(obj: Any) -> int:
    return sum(t.numel() * t.element_size() for _, t in _tensors(obj))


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
    """Write a checkpoint of plain containers atomically, with its sha256 digest.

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
    return write_checkpoint(payload, path)


def write_checkpoint(payload: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Write a payload dict (``format_version``, ``model``, ...) with its digest, atomically.

    Raises:
        NonFiniteWeightsError, DiskFullError: see :func:`save_checkpoint`.
    """
    path = Path(path)
    payload = _to_cpu(dict(payload))
    bad = nonfinite_tensors(payload.get("model", {}))
    if bad:
        kept = f"the previous {path.name} is unchanged" if path.exists() else "nothing was written"
        raise NonFiniteWeightsError(
            f"refusing to save {path}: {len(bad)} weight tensors hold NaN/inf (e.g. "
            f"{_head(bad, 3)}); training diverged ({kept}). Lower optim.lr or set "
            "optim.grad_clip"
        )
    payload[INTEGRITY_KEY] = {"algorithm": "sha256", "digest": payload_digest(payload)}
    need = _nbytes(payload)
    what = f"checkpoint {path.name}"
    check_free_space(path, need, what=what, option="run_dir", margin=MB, margin_fraction=0.0)
    kept = f"the previous {path.name} is intact" if path.exists() else "no checkpoint was written"
    with disk_full_guard(path, what=what, option="run_dir", need=need, kept=kept):
        atomic_torch_save(payload, path)
    return path


def _corrupted(path: Path, reason: str) -> CheckpointCorruptedError:
    """The error for a damaged checkpoint, naming the checkpoints to use instead."""
    others = sorted((p for p in path.parent.glob("*.pt") if p != path and p.is_file()),
                    key=lambda p: (p.name != "best.pt", p.name))
    use = (f"use another checkpoint ({', '.join(str(p) for p in others)}) or one of an "
           "earlier run" if others else "use a checkpoint of an earlier run")
    more = (" This run cannot be resumed from it: start it again with overwrite=true, or "
            "start a new run." if path.name == "last.pt" else "")
    return CheckpointCorruptedError(
        f"checkpoint {path} is corrupted ({reason}); nothing was loaded from it. The file "
        f"was damaged after it was written (disk or copy error, or edited): {use}.{more}"
    )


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
    payload = _torch_load(path)
    if not isinstance(payload, dict) or "format_version" not in payload:
        raise CheckpointMismatchError(f"{path} is not a lift3d_rl checkpoint")
    verify_payload(payload, path)
    if isinstance(payload.get("config"), dict):  # saved by an older version: today's keys
        from lift3d_rl.config import upgrade_config_dict

        payload["config"] = upgrade_config_dict(payload["config"])
    return payload


def _torch_load(path: Path) -> Any:
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except (PermissionError, IsADirectoryError):
        raise
    except Exception as err:  # truncated zip, garbage bytes, a damaged pickle: many types
        if (kind := _text_kind(path)) is not None:  # e.g. checkpoint=<run>/summary.json
            raise CheckpointMismatchError(
                f"{path} is not a checkpoint but a {kind} file; pass a .pt checkpoint (e.g. "
                "<run>/checkpoints/best.pt) or a run directory") from None
        first = str(err).strip().split(". ")[0][:160]  # torch's advice on miniz errors is moot
        raise _corrupted(path, f"unreadable, truncated or not a torch file: "
                               f"{type(err).__name__}: {first}") from err


def _text_kind(path: Path) -> str | None:
    """``"JSON"``/``"text"`` when the file is plain UTF-8 text (a checkpoint never is)."""
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
        text = head.decode("utf-8")
    except UnicodeDecodeError as err:  # binary, unless only the cut at 64 KiB split a char
        if err.start < len(head) - 3:
            return None
        text = head[: err.start].decode("utf-8")
    except OSError:
        return None
    if not text.strip():
        return None  # empty: a damaged (truncated) file
    return "JSON" if text.lstrip()[:1] in "{[" else "text"


def verify_payload(payload: Mapping[str, Any], path: str | os.PathLike) -> None:
    """Check a loaded lift3d_rl checkpoint's digest and weights (see :func:`load_checkpoint`)."""
    path = Path(path)
    version = payload.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise CheckpointMismatchError(
            f"{path} has checkpoint format {version!r}; this lift3d_rl reads formats up to "
            f"{FORMAT_VERSION} (upgrade lift3d_rl)"
        )
    stored = payload.get(INTEGRITY_KEY)
    if stored is None and version >= 2:
        raise _corrupted(path, "its integrity digest is missing")
    if stored is None:
        warnings.warn(f"{path} predates checkpoint digests (format 1): it cannot be verified",
                      RuntimeWarning, stacklevel=3)
    elif not isinstance(stored, Mapping) or stored.get("digest") != payload_digest(payload):
        raise _corrupted(path, "sha256 digest mismatch: its content changed after saving")
    bad = nonfinite_tensors(payload.get("model", {}))
    if bad:
        raise _corrupted(path, f"{len(bad)} weight tensors hold NaN/inf, e.g. {_head(bad, 3)}")


def load_weights_file(path: str | os.PathLike) -> Any:
    """``torch.load(weights_only=True)`` of a weights file, with damaged files made clear.

    A lift3d_rl checkpoint (e.g. a stage-1 run's ``best.pt`` given as
    ``policy.encoder.checkpoint``) is verified like :func:`load_checkpoint`; any other
    state dict (official or timm weights) has no digest, so only unreadable files and
    non-finite tensors are caught.

    Raises:
        CheckpointCorruptedError: unreadable, failing its digest, or non-finite tensors.
    """
    path = Path(path)
    payload = _torch_load(path)
    if isinstance(payload, dict) and "format_version" in payload and "model" in payload:
        verify_payload(payload, path)
        return payload
    bad = nonfinite_tensors(payload)
    if bad:
        raise _corrupted(path, f"{len(bad)} tensors hold NaN/inf, e.g. {_head(bad, 3)}")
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


_BOOKKEEPING = ("resume", "overwrite", "run_dir")


def resume_note(saved: Mapping[str, Any], current: Mapping[str, Any]) -> str | None:
    """A note listing the resumable settings a resume changes (``None`` if none do).

    Changes to ``eval.*`` are called out: evaluations from now on use the new protocol,
    while earlier ``metrics.csv`` rows and the ``best.pt`` chosen so far used the old one.
    """
    a, b = flatten_config(saved), flatten_config(current)
    missing = "<missing>"
    changed = {k: (a.get(k, missing), b.get(k, missing)) for k in sorted(set(a) | set(b))
               if a.get(k, missing) != b.get(k, missing)
               and not any(k == p or k.startswith(p + ".") for p in _BOOKKEEPING)}
    if not changed:
        return None
    lines = "; ".join(f"{k}: {x!r} -> {y!r}" for k, (x, y) in changed.items())
    note = f"[lift3d_rl] resuming with changed settings: {lines}."
    if any(k.startswith("eval.") for k in changed):
        note += (" The evaluation protocol changed: evaluations from now on use the new one; "
                 "earlier rows of metrics.csv and the best.pt chosen so far used the old one.")
    return note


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
