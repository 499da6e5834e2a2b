"""The Triton FPS kernel picks the torch reference's indices (run on CPU by Triton's
interpreter, in a subprocess: ``TRITON_INTERPRET`` is read when triton is imported)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest
import torch

from lift3d_rl.geometry import farthest_point_sample

pytest.importorskip("triton")

CHECK = textwrap.dedent("""
    import torch
    from lift3d_rl.geometry import farthest_point_sample as fps
    g = torch.Generator().manual_seed(0)
    cases = [
        (torch.rand(3, 200, 3, generator=g), 50, 7),        # N not a power of two, start 7
        (torch.rand(2, 64, 5, generator=g) * 4 - 2, 64, 0),  # all points, extra channels
        (torch.randint(0, 4, (2, 90, 3), generator=g).float(), 30, 3),  # many exact ties
        (torch.rand(1, 301, 3, generator=g)[:, ::2], 40, 1),  # strided input, start 1
    ]
    for xyz, m, start in cases:
        ref = fps(xyz, m, start, backend="torch")
        tri = fps(xyz, m, start, backend="triton")
        assert tri.dtype == torch.int64 and tri.shape == ref.shape
        assert torch.equal(tri, ref), (xyz.shape, m, start, tri, ref)
    print("ok", len(cases))
""")


def test_triton_kernel_returns_the_reference_indices_given_the_same_start():
    env = {**os.environ, "TRITON_INTERPRET": "1",
           "PYTHONPATH": os.pathsep.join(sys.path)}
    res = subprocess.run([sys.executable, "-c", CHECK], env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0 and "ok 4" in res.stdout, res.stderr[-3000:]


@pytest.mark.skipif(torch.cuda.is_available() or os.environ.get("TRITON_INTERPRET") == "1",
                    reason="the error is for CPU tensors without the interpreter")
def test_triton_backend_on_cpu_tensors_names_the_fix():
    with pytest.raises(ValueError, match="backend='torch'"):
        farthest_point_sample(torch.rand(1, 8, 3), 4, backend="triton")
    # auto on CPU keeps fpsample (the same indices as the reference here)
    xyz = torch.rand(2, 100, 3, generator=torch.Generator().manual_seed(1))
    assert torch.equal(farthest_point_sample(xyz, 20, backend="auto"),
                       farthest_point_sample(xyz, 20, backend="torch"))
