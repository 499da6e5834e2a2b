"""Import order: with a CUDA torch build (which ships triton) and ``MUJOCO_GL=osmesa``,
importing mujoco before torch/tensordict/torchrl segfaults inside triton. The package
imports torch, tensordict and torchrl first, so user code that imports ``lift3d_rl``
(or any of its modules) first is safe. Each case runs in a fresh interpreter."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

CASES = {
    "envs": "from lift3d_rl.envs import make_metaworld_env",
    "data": "import lift3d_rl.data; from lift3d_rl.envs import make_metaworld_env",
    "gl": "from lift3d_rl.envs.gl import configure_mujoco_gl; configure_mujoco_gl(); "
    "from lift3d_rl.envs import make_metaworld_env",
}


@pytest.mark.mujoco
@pytest.mark.parametrize("first", list(CASES), ids=list(CASES))
def test_package_first_then_osmesa_render_works(first):
    code = (
        f"{CASES[first]}\n"
        "env = make_metaworld_env('reach', image_size=64, num_points=64)\n"
        "td = env.reset(seed=0)\n"
        "assert td['point_cloud'].shape == (64, 3), td['point_cloud'].shape\n"
        "env.close()\n"
        "print('ok')\n"
    )
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    env.pop("PYOPENGL_PLATFORM", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=240)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), (
        f"exit {out.returncode}\nstdout: {out.stdout[-2000:]}\nstderr: {out.stderr[-2000:]}"
    )
