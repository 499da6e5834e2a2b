"""Batched point-cloud primitives in pure torch: farthest point sampling, kNN, gather.

Shared by the env-side sampling fallback, the Lift3D tokenizer and the point-cloud
baselines. Every function treats each batch element independently (no statistics are
shared across the batch), and is deterministic: FPS starts from a fixed index.
"""

from __future__ import annotations

import torch

FPS_BACKENDS = ("torch", "fpsample", "triton", "auto")
FPS_FLOAT32_LIMIT = 1e18
"""Coordinates (m) beyond which float32 squared distances may overflow (12 * L**2 > 3.4e38);
the env-side FPS then scales the cloud by a power of two first."""


def farthest_point_sample(
    xyz: torch.Tensor, num_samples: int, start: int = 0, *, backend: str = "torch"
) -> torch.Tensor:
    """Indices of ``num_samples`` farthest points, per batch element.

    Args:
        xyz: ``(B, N, 3)`` points.
        num_samples: how many indices to return; must be ``<= N``.
        start: index of the first selected point (deterministic start).
        backend: ``"torch"`` (batched loop, any device; the reference), ``"fpsample"``
            (fpsample's compiled exact FPS per sample, CPU tensors only: the same sequence
            except where equidistant points tie; 20-50x faster than the loop on a busy
            2-core CPU), ``"triton"`` (one kernel launch for the whole loop, CUDA:
            :mod:`lift3d_rl.fps_triton`; the same indices as the loop), or ``"auto"``
            (fpsample on CPU, triton on CUDA where available and ``N`` fits, else torch).

    Returns:
        ``(B, num_samples)`` int64 indices into ``N``, without repetition.
    """
    if xyz.dim() != 3 or xyz.shape[-1] < 3:
        raise ValueError(f"xyz must have shape (B, N, 3); got {tuple(xyz.shape)}")
    b, n, _ = xyz.shape
    if not 0 < num_samples <= n:
        raise ValueError(f"num_samples must be in [1, {n}] for {n} points; got {num_samples}")
    if backend not in FPS_BACKENDS:
        raise ValueError(f"unknown FPS backend {backend!r}; expected one of {FPS_BACKENDS}")
    if backend == "fpsample" or (backend == "auto" and xyz.device.type == "cpu"):
        return _fpsample_fps(xyz, num_samples, start)
    if backend in ("triton", "auto"):
        from lift3d_rl import fps_triton

        if backend == "triton" or (fps_triton.available(xyz.device)
                                   and n <= fps_triton.MAX_POINTS):
            return fps_triton.farthest_point_sample_triton(xyz, num_samples, start)
    pts = xyz[..., :3]
    idx = torch.empty(b, num_samples, dtype=torch.long, device=xyz.device)
    dist = torch.full((b, n), float("inf"), dtype=pts.dtype, device=xyz.device)
    cur = torch.full((b,), start, dtype=torch.long, device=xyz.device)
    ar = torch.arange(b, device=xyz.device)
    for i in range(num_samples):
        idx[:, i] = cur
        d = (pts - pts[ar, cur].unsqueeze(1)).square().sum(-1)
        dist = torch.minimum(dist, d)
        cur = dist.argmax(-1)
    return idx


def _fpsample_fps(xyz: torch.Tensor, num_samples: int, start: int) -> torch.Tensor:
    import fpsample
    import numpy as np

    if xyz.device.type != "cpu":
        raise ValueError("the fpsample FPS backend needs CPU tensors; use backend='torch'")
    pts = xyz[..., :3].detach().float().numpy()
    idx = [fpsample.fps_sampling(p, num_samples, start_idx=start) for p in pts]
    return torch.from_numpy(np.stack(idx).astype(np.int64))


KNN_BACKENDS = ("torch", "numpy", "auto")


def knn(query: torch.Tensor, ref: torch.Tensor, k: int, *, backend: str = "torch") -> torch.Tensor:
    """Indices of the ``k`` nearest ``ref`` points of each ``query`` point.

    Args:
        query: ``(B, M, 3)``.
        ref: ``(B, N, 3)`` with ``N >= k``.
        k: neighbours per query.
        backend: ``"torch"`` (``topk``, any device; the reference), ``"numpy"``
            (``np.argpartition`` then a sort of the ``k`` winners, CPU tensors only; ~3x
            faster than CPU ``topk`` for 64 of 1024; the same sets except where points at
            the k-th distance tie), or ``"auto"`` (numpy on CPU, torch elsewhere).

    Returns:
        ``(B, M, k)`` int64 indices into ``N``, nearest first.
    """
    if k > ref.shape[1]:
        raise ValueError(f"k={k} exceeds the {ref.shape[1]} reference points")
    if backend not in KNN_BACKENDS:
        raise ValueError(f"unknown kNN backend {backend!r}; expected one of {KNN_BACKENDS}")
    d = torch.cdist(query[..., :3], ref[..., :3])
    if backend == "numpy" or (backend == "auto" and d.device.type == "cpu"):
        return _numpy_topk_smallest(d, k)
    return d.topk(k, dim=-1, largest=False, sorted=True).indices


def _numpy_topk_smallest(d: torch.Tensor, k: int) -> torch.Tensor:
    import numpy as np

    if d.device.type != "cpu":
        raise ValueError("the numpy kNN backend needs CPU tensors; use backend='torch'")
    dn = d.detach().numpy()
    if k < dn.shape[-1]:
        part = np.argpartition(dn, k - 1, axis=-1)[..., :k]
    else:
        part = np.broadcast_to(np.arange(dn.shape[-1]), dn.shape)
    order = np.argsort(np.take_along_axis(dn, part, axis=-1), axis=-1, kind="stable")
    return torch.from_numpy(np.take_along_axis(part, order, axis=-1).astype(np.int64))


def gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather rows of ``x`` (B, N, C) with ``idx`` (B, *S) -> (B, *S, C).

    Implemented as one ``index_select`` over the flattened ``(B * N, C)`` rows: the index
    tensor stays ``B * prod(S)`` long instead of being expanded over ``C`` channels (an
    expanded int64 index is 2x the size of the float32 output it gathers).
    """
    b, n, c = x.shape
    offsets = torch.arange(b, device=idx.device).mul_(n).view(b, *([1] * (idx.dim() - 1)))
    out = x.reshape(b * n, c).index_select(0, (idx + offsets).reshape(-1))
    return out.reshape(*idx.shape, c)


def normalize_to_box(
    xyz: torch.Tensor, low: torch.Tensor | list[float], high: torch.Tensor | list[float]
) -> torch.Tensor:
    """Map world-frame points from the box ``[low, high]`` to ``[-1, 1]^3`` (sample-independent)."""
    low_t = torch.as_tensor(low, dtype=xyz.dtype, device=xyz.device)
    high_t = torch.as_tensor(high, dtype=xyz.dtype, device=xyz.device)
    return (xyz - low_t) / (high_t - low_t) * 2 - 1


def normalize_unit_sphere(xyz: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Per cloud: subtract the centroid and divide by the largest radius (official Lift3D).

    Rows with a NaN/inf coordinate (what :class:`~lift3d_rl.envs.CropBox` emits for
    cropped points) are ignored: the centroid and radius come from the valid rows only,
    and invalid rows come out as NaN rows. A cloud without any valid row stays all NaN.

    Args:
        xyz: ``(..., N, 3)`` points; each cloud (last two dims) is normalised on its own.
        eps: lower bound on the radius (a cloud of identical points maps to the origin).

    Returns:
        ``(..., N, 3)``: valid rows inside the unit ball, invalid rows NaN.

    Raises:
        ValueError: ``xyz`` is not ``(..., N, 3)`` with ``N >= 1``.

    Examples:
        >>> normalize_unit_sphere(torch.tensor([[0.0, 0, 0], [2, 0, 0], [float("nan"), 0, 0]]))
        tensor([[-1.,  0.,  0.],
                [ 1.,  0.,  0.],
                [nan, nan, nan]])
    """
    if xyz.dim() < 2 or xyz.shape[-1] != 3 or xyz.shape[-2] == 0:
        raise ValueError(
            f"unit-sphere normalisation needs clouds of shape (..., N, 3) with N >= 1; got "
            f"{tuple(xyz.shape)}"
        )
    # Branch-free masking (no host sync on GPU); for clouds without invalid rows it computes
    # exactly mean-centring and max-radius scaling.
    valid = torch.isfinite(xyz).all(-1, keepdim=True)  # (..., N, 1)
    zeroed = torch.where(valid, xyz, 0.0)
    count = valid.sum(dim=-2, keepdim=True).clamp_min(1)
    centred = zeroed - zeroed.sum(dim=-2, keepdim=True) / count
    dist = torch.where(valid, centred.norm(dim=-1, keepdim=True), 0.0)
    radius = dist.amax(dim=-2, keepdim=True)
    return torch.where(valid, centred / radius.clamp_min(eps), torch.nan)


NORMALIZATIONS: tuple[str, ...] = ("workspace", "unit_sphere")
"""Point normalisations of the encoders (``policy.encoder.normalize``)."""


def normalize_points(
    points: torch.Tensor, mode: str, low: torch.Tensor, high: torch.Tensor
) -> torch.Tensor:
    """Normalise world-frame points, each sample on its own.

    Args:
        points: ``(B, N, 3)`` world-frame points in metres.
        mode: ``"workspace"`` maps the fixed box ``[low, high]`` to ``[-1, 1]^3`` (the same
            affine map for every sample); ``"unit_sphere"`` subtracts each sample's centroid
            and divides by its largest radius.
        low: ``(3,)`` lower corner of the workspace box.
        high: ``(3,)`` upper corner of the workspace box.

    Returns:
        ``(B, N, 3)`` normalised points.
    """
    if mode == "workspace":
        return normalize_to_box(points, low, high)
    if mode == "unit_sphere":
        return normalize_unit_sphere(points)
    raise ValueError(
        f"unknown point normalisation {mode!r}; expected one of {list(NORMALIZATIONS)} "
        "(set policy.encoder.normalize=...)"
    )
