"""Farthest point sampling as one Triton kernel launch (the GPU path's FPS).

The torch reference (:func:`lift3d_rl.geometry.farthest_point_sample`, ``backend="torch"``)
is a Python loop of ``num_samples`` iterations, each a handful of kernel launches: ~900
iterations and ~7,000 launches per tokenizer forward of the paper policy. Here one program
per cloud keeps the cloud and its running distances on chip and runs the whole loop
inside the kernel: one launch per FPS call. Same algorithm, same order of operations and
the same tie rule (the lowest index among equal distances) as the reference, so both
return the same indices given the same start (checked on CPU with Triton's interpreter,
``TRITON_INTERPRET=1``; on a GPU, fused multiply-adds may round a near-tie differently).

Clouds of up to :data:`MAX_POINTS` points (the whole cloud sits in one program's
registers); larger ones use the torch reference.
"""

from __future__ import annotations

import functools
import os

import torch

MAX_POINTS = 16384


@functools.cache
def _kernel():
    import triton
    import triton.language as tl

    @triton.jit(do_not_specialize=["n", "num_samples", "start"])
    def fps_kernel(xyz_ptr, out_ptr, n, num_samples, start, stride_b, stride_n,
                   BLOCK: tl.constexpr):
        b = tl.program_id(0)
        offs = tl.arange(0, BLOCK)
        mask = offs < n
        base = xyz_ptr + b * stride_b
        x = tl.load(base + offs * stride_n, mask=mask, other=0.0)
        y = tl.load(base + offs * stride_n + 1, mask=mask, other=0.0)
        z = tl.load(base + offs * stride_n + 2, mask=mask, other=0.0)
        dist = tl.where(mask, float("inf"), -1.0)  # padding lanes never win the argmax
        cur = start
        for i in range(num_samples):
            tl.store(out_ptr + b * num_samples + i, cur.to(tl.int64))
            p = base + cur * stride_n
            dx = x - tl.load(p)
            dy = y - tl.load(p + 1)
            dz = z - tl.load(p + 2)
            dist = tl.minimum(dist, dx * dx + dy * dy + dz * dz)
            cur = tl.argmax(dist, axis=0)  # first index of the maximum, like torch

    return fps_kernel


def available(device: torch.device) -> bool:
    """True when the Triton kernel can run on ``device`` (CUDA with triton installed, or
    any device under ``TRITON_INTERPRET=1``)."""
    if device.type != "cuda" and os.environ.get("TRITON_INTERPRET") != "1":
        return False
    try:
        import triton  # noqa: F401
    except ImportError:
        return False
    return True


def farthest_point_sample_triton(xyz: torch.Tensor, num_samples: int, start: int = 0
                                 ) -> torch.Tensor:
    """``(B, N, 3+)`` points -> ``(B, num_samples)`` int64 FPS indices, one kernel launch.

    Raises:
        ValueError: the kernel cannot run on these points' device, or ``N`` is above
            :data:`MAX_POINTS` (use the torch backend).
    """
    if not available(xyz.device):
        raise ValueError(f"the triton FPS backend needs CUDA tensors and triton (got "
                         f"{xyz.device}); use backend='torch'")
    b, n = xyz.shape[:2]
    if n > MAX_POINTS:
        raise ValueError(f"the triton FPS backend takes up to {MAX_POINTS} points; got {n} "
                         "(use backend='torch')")
    import triton

    pts = xyz[..., :3].float().contiguous()
    out = torch.empty(b, num_samples, dtype=torch.long, device=xyz.device)
    if b == 0:
        return out
    block = max(triton.next_power_of_2(n), 16)
    _kernel()[(b,)](pts, out, n, num_samples, int(start), pts.stride(0), pts.stride(1),
                    BLOCK=block, num_warps=4 if block <= 2048 else 8 if block <= 8192 else 16)
    return out
