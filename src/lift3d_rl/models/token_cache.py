"""Tokenisation done once: every demonstration cloud's FPS centres and kNN groups, cached.

The Lift3D tokenizer's farthest-point sampling and kNN grouping depend only on the point
cloud (and on the tokenizer's settings: normalisation, crop box, tokens, stages, k), not
on any weight. Without augmentation a demonstration cloud is the same at every epoch, so
its groups are computed once (:func:`attach_token_index`) and stored next to the cloud
under :data:`~lift3d_rl.keys.TOKEN_INDEX`; the tokenizer then reuses them
(:class:`~lift3d_rl.models.encoders.lift3d.TokenizeModule`) and the tokens are
bit-identical to the live path. Evaluation (env observations carry no index) keeps
computing them live.

``data.token_cache``:

* ``"memory"`` (default): computed at dataset load, kept with the training data.
* ``"disk"``: also saved as ``<data.root>/token_cache/<key>.pt`` (written to a temporary
  path, then renamed) and reused by later runs. The key hashes the tokenizer's settings
  and the clouds' bytes, so a change of either computes a new file. Each file carries the
  SHA-256 of its index, checked on load: a damaged file (flipped bits, a truncated copy)
  is recomputed and replaced, with a warning, never used.
* ``"off"``: tokenize live at every step.

Augmentation changes the clouds at every step, so the cache must not be used then:
:func:`cache_mode` returns ``"off"`` when :func:`augmentation_on` says so. That hook reads
``cfg.data.augment`` / ``cfg.augment`` (any truthy value whose ``enabled`` is not false);
an augmentation option elsewhere adds its check there.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from tensordict import TensorDictBase
from torch import nn

from lift3d_rl.atomic import atomic_path
from lift3d_rl.keys import POINT_CLOUD, TOKEN_INDEX
from lift3d_rl.models import tokenizer as tok
from lift3d_rl.models.encoders.lift3d import TokenizeModule

if TYPE_CHECKING:  # imported where used: the encoder module loads the backbones
    from lift3d_rl.models.encoders.lift3d import PointTokenize

TOKEN_CACHE_MODES = ("memory", "disk", "off")
CACHE_VERSION = 2  # bump when the index or file layout changes (2: files carry a digest)
# clouds tokenized per chunk while building the cache (bounds the kNN distance matrices)
CHUNK = 256


def augmentation_on(cfg: Any) -> bool:
    """True when the run augments its training clouds (the token cache must be bypassed)."""
    for holder in (getattr(cfg, "data", None), cfg):
        aug = getattr(holder, "augment", None) if holder is not None else None
        if aug and getattr(aug, "enabled", True):
            return True
    return False


def cache_mode(cfg: Any) -> str:
    """``cfg.data.token_cache``, or ``"off"`` under augmentation.

    Raises:
        ValueError: an unknown mode, naming the choices.
    """
    mode = getattr(getattr(cfg, "data", None), "token_cache", "memory")
    if mode not in TOKEN_CACHE_MODES:
        raise ValueError(f"unknown data.token_cache {mode!r}; expected one of "
                         f"{list(TOKEN_CACHE_MODES)}")
    return "off" if augmentation_on(cfg) else mode


def find_tokenize(policy: nn.Module) -> PointTokenize | None:
    """The policy's :class:`~lift3d_rl.models.encoders.lift3d.PointTokenize` (None: no
    Lift3D tokenizer reads ``point_cloud``, so there is nothing to cache)."""
    found = [m.module for m in policy.modules() if isinstance(m, TokenizeModule)]
    return found[0] if len(found) == 1 else None


def settings_of(tokenize: PointTokenize, num_points: int) -> dict[str, Any]:
    """Everything the index depends on besides the clouds (the cache key's settings part)."""
    t = tokenize.tokenizer
    return {
        "version": CACHE_VERSION, "num_points": num_points, "normalize": tokenize.normalize,
        "crop_low": [round(float(v), 9) for v in tokenize.crop_low],
        "crop_high": [round(float(v), 9) for v in tokenize.crop_high],
        "layout": t.index_layout(num_points), "fps": tok.FPS_BACKEND, "knn": tok.KNN_BACKEND,
    }


def _dtype(num_points: int) -> torch.dtype:
    return torch.int16 if num_points <= torch.iinfo(torch.int16).max else torch.int32


@torch.no_grad()
def token_index(tokenize: PointTokenize, points: torch.Tensor, chunk: int = CHUNK) -> torch.Tensor:
    """The token index ``(M, L)`` of clouds ``(M, N, 3)``, in chunks, on their device.

    Stored as int16 (int32 past 32767 points): the paper's 1024-point index is 58,240
    entries, 114 KiB per cloud.
    """
    n = points.shape[-2]
    parts = [tokenize.token_index(points[i : i + chunk]) for i in range(0, points.shape[0], chunk)]
    return torch.cat(parts).to(_dtype(n))


def cache_key(tokenize: PointTokenize, points: torch.Tensor) -> str:
    """Hex digest of the tokenizer settings and the clouds' bytes."""
    h = hashlib.sha256(json.dumps(settings_of(tokenize, points.shape[-2]),
                                  sort_keys=True).encode())
    h.update(str(tuple(points.shape)).encode())
    h.update(points.detach().float().contiguous().cpu().numpy().tobytes())
    return h.hexdigest()[:24]


def index_digest(index: torch.Tensor) -> str:
    """SHA-256 of an index's dtype, shape and bytes (what a cache file is checked against)."""
    h = hashlib.sha256(f"{index.dtype}{tuple(index.shape)}".encode())
    h.update(index.detach().contiguous().cpu().numpy().tobytes())
    return h.hexdigest()


def _read_cache_file(path: Path, expected_shape: tuple[int, int]) -> torch.Tensor | None:
    """The index stored at ``path``, or None (with a warning naming the file) when it cannot
    be read, has another shape or fails its digest."""
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        index, digest = payload["index"], payload["sha256"]
        problem = ("its digest does not match its content" if index_digest(index) != digest
                   else None if tuple(index.shape) == expected_shape
                   else f"it holds an index of shape {tuple(index.shape)}, not {expected_shape}")
    except Exception as err:  # noqa: BLE001 - any unreadable file is recomputed
        problem = f"it cannot be read ({type(err).__name__})"
    if problem is None:
        return index
    warnings.warn(f"token cache file {path} is damaged ({problem}): recomputing the token "
                  "index and replacing the file", stacklevel=3)
    return None


def _load_or_compute(tokenize: PointTokenize, points: torch.Tensor, cache_dir: Path | None
                     ) -> torch.Tensor:
    if cache_dir is None:
        return token_index(tokenize, points)
    path = cache_dir / f"{cache_key(tokenize, points)}.pt"
    if path.exists():
        shape = (points.shape[0], tokenize.tokenizer.index_size(points.shape[-2]))
        cached = _read_cache_file(path, shape)
        if cached is not None:
            return cached.to(points.device)
    index = token_index(tokenize, points)
    cpu = index.cpu()
    with atomic_path(path) as tmp:
        torch.save({"index": cpu, "sha256": index_digest(cpu)}, tmp)
    return index


def attach_token_index(data: TensorDictBase, policy: nn.Module, *,
                       cache_dir: str | os.PathLike | None = None) -> bool:
    """Store the token index of every cloud of ``data`` under ``TOKEN_INDEX``, in place.

    Args:
        data: demonstration steps, batch ``[M]``, with ``point_cloud`` ``(M, N, 3)``.
        policy: the policy whose tokenizer will read the index.
        cache_dir: also keep the index on disk there (reused when the key matches).

    Returns:
        False (nothing done) when the policy has no Lift3D tokenizer or ``data`` has no
        ``point_cloud``.
    """
    tokenize = find_tokenize(policy)
    if tokenize is None or POINT_CLOUD not in data.keys() or data.batch_size[0] == 0:
        return False
    points = data.get(POINT_CLOUD)
    if points.dim() != 3:  # e.g. observation histories: tokenized live
        return False
    index = _load_or_compute(tokenize, points, None if cache_dir is None else Path(cache_dir))
    data.set(TOKEN_INDEX, index.to(points.device))
    return True


def prepare_training_data(cfg: Any, policy: nn.Module, *splits: TensorDictBase) -> str:
    """Attach the token index to each split as ``cfg`` asks; returns the mode applied.

    ``"off"`` (no cache) is also returned when the policy has no Lift3D tokenizer.
    """
    mode = cache_mode(cfg)
    if mode == "off":
        return mode
    cache_dir = Path(cfg.data.root) / "token_cache" if mode == "disk" else None
    done = [attach_token_index(s, policy, cache_dir=cache_dir) for s in splits]
    return mode if any(done) else "off"
