"""The weights-file format: how lift3d_rl writes, reads and verifies ``.pt`` files.

One home below :mod:`lift3d_rl.models` (which loads pretrained and stage-1 weights) and
:mod:`lift3d_rl.training` (which saves and resumes runs), so neither imports the other for
it.

Nothing is pickled: a file is written with ``torch.save`` of dicts, lists, tensors and
numbers, and read back with ``torch.load(weights_only=True)``. Files are written to a
temporary path in the same directory and renamed, so an interrupted save (Ctrl-C, a full
disk) never leaves a truncated file behind.

Integrity: every lift3d_rl file stores the sha256 of its whole content (each tensor's
dtype, shape and bytes, and every other entry; :func:`payload_digest`) under
``"integrity"``, and every reader recomputes it. A flipped byte in a weight tensor, a
truncated or garbage file, or non-finite weights raise one :class:`CheckpointCorruptedError`
that names the file and the checkpoints to use instead; nothing is loaded from it.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import warnings
from collections import OrderedDict
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from lift3d_rl.atomic import atomic_path
from lift3d_rl.disk import MB, check_free_space, disk_full_guard

__all__ = [
    "FORMAT_VERSION",
    "INTEGRITY_KEY",
    "CheckpointCorruptedError",
    "CheckpointMismatchError",
    "NonFiniteWeightsError",
    "atomic_torch_save",
    "load_torch_file",
    "load_weights_file",
    "nonfinite_tensors",
    "payload_digest",
    "read_state_dict",
    "short_list",
    "verify_payload",
    "write_checkpoint",
]

FORMAT_VERSION = 2  # 2: adds the sha256 "integrity" entry (1 still loads, unverified)
INTEGRITY_KEY = "integrity"


class CheckpointMismatchError(ValueError):
    """A checkpoint does not fit the config or model it is loaded into."""


class CheckpointCorruptedError(RuntimeError):
    """A checkpoint file is damaged: unreadable, failing its digest, or non-finite weights."""


class NonFiniteWeightsError(RuntimeError):
    """A model with NaN/inf weights was about to be saved over a good checkpoint."""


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
            # torch sets a state dict's ``_metadata`` as a plain attribute (not in the stubs)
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
            f"{short_list(bad, 3)}); training diverged ({kept}). Lower optim.lr or set "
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


def load_torch_file(path: Path) -> Any:
    """``torch.load(weights_only=True)`` on CPU; a damaged file raises
    :class:`CheckpointCorruptedError` (naming the checkpoints to use instead)."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except (PermissionError, IsADirectoryError):
        raise
    except Exception as err:  # truncated zip, garbage bytes, a damaged pickle: many types
        if (obj := _pickled_object(err)) is not None:  # an intact file of another program
            raise CheckpointMismatchError(
                f"{path} is not a lift3d_rl checkpoint: it holds a pickled Python object "
                f"({obj}), as torch.save(model) or another library writes, and lift3d_rl "
                "never unpickles objects (that could run any code). Pass a lift3d_rl run "
                "directory or its checkpoints/best.pt (plain state dicts, the run's config "
                "and counters); to start a BC run from another program's encoder weights, save "
                "its state_dict() with torch.save and pass policy.encoder.checkpoint=<file>"
                ) from None
        if (kind := _text_kind(path)) is not None:  # e.g. checkpoint=<run>/summary.json
            raise CheckpointMismatchError(
                f"{path} is not a checkpoint but a {kind} file; pass a .pt checkpoint (e.g. "
                "<run>/checkpoints/best.pt) or a run directory") from None
        first = str(err).strip().split(". ")[0][:160]  # torch's advice on miniz errors is moot
        raise _corrupted(path, f"unreadable, truncated or not a torch file: "
                               f"{type(err).__name__}: {first}") from err


def _pickled_object(err: Exception) -> str | None:
    """The class a ``weights_only`` load refused, when ``err`` says so (the file is intact)."""
    text = str(err)
    if "Weights only load failed" not in text:
        return None
    # only a named class means an intact file: a damaged pickle fails in other ways
    found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", text)
    return found.group(1) if found else None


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
        raise _corrupted(path, f"{len(bad)} weight tensors hold NaN/inf, e.g. {short_list(bad, 3)}")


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
    payload = load_torch_file(path)
    if isinstance(payload, dict) and "format_version" in payload and "model" in payload:
        verify_payload(payload, path)
        return payload
    bad = nonfinite_tensors(payload)
    if bad:
        raise _corrupted(path, f"{len(bad)} tensors hold NaN/inf, e.g. {short_list(bad, 3)}")
    return payload


def short_list(items: list[str], n: int = 8) -> str:
    """The first ``n`` of ``items``, comma-separated, with how many more there are."""
    shown = ", ".join(items[:n])
    return shown + (f", ... (+{len(items) - n} more)" if len(items) > n else "")


_WRAPPERS = ("state_dict", "model", "r3m")  # timm/lightning saves, MAE/VC-1, R3M


def read_state_dict(path: str | os.PathLike, wrappers: Sequence[str] = _WRAPPERS) -> dict[str, Any]:
    """Read a local weights file (``torch.load(weights_only=True)``, CPU).

    A dict wrapped under the first of ``wrappers`` it has (``"state_dict"``, ``"model"``,
    ``"r3m"``) is unwrapped. ``argparse.Namespace`` (the ``args`` entry of MAE-style
    checkpoints) is allowed; any other non-tensor object is refused.

    A lift3d_rl checkpoint (e.g. a stage-1 run's ``best.pt``) is verified against its digest
    (:func:`load_weights_file`); any file with NaN/inf is refused.

    Raises:
        FileNotFoundError: the file does not exist (names ``policy.encoder.checkpoint``).
        CheckpointCorruptedError: unreadable, failing its digest, or non-finite tensors.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"checkpoint {str(path)!r} not found (policy.encoder.checkpoint=...)"
        )
    with torch.serialization.safe_globals([argparse.Namespace]):
        state = load_weights_file(path)
    for wrapper in wrappers:
        if isinstance(state, dict) and isinstance(state.get(wrapper), dict):
            return state[wrapper]
    if not isinstance(state, dict):
        kind = type(state).__name__
        raise ValueError(f"checkpoint {str(path)!r} holds a {kind}, not a state dict")
    return state
