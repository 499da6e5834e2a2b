"""MuJoCo's GL back-end is chosen where an env is built, not by importing the packages.

Each case runs in a fresh interpreter: it imports the packages (``torchrl.envs`` imports
``mujoco`` on the way, so mujoco is imported before any choice), checks that the GL
variables are as the user left them, then builds a MetaWorld env and checks that its depth
cloud has real content: the gripper the simulator reports is in it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from lift3d_rl.envs import gl

VARS = ("MUJOCO_GL", "PYOPENGL_PLATFORM", gl._PROBED_FLAG)

SCRIPT = """
import json, os, sys
names = {names!r}
report = {{"start": {{k: os.environ.get(k) for k in names}}}}
import lift3d_rl, lift3d_rl.envs, lift3d_rl.data, lift3d_rl.training, lift3d_rl.deploy
import torch
report["imported"] = {{k: os.environ.get(k) for k in names}}
report["context_at_import"] = sys.modules["mujoco"].gl_context.GLContext.__module__
from lift3d_rl.envs import make_metaworld_env, unwrap_metaworld
env = make_metaworld_env("reach", image_size=64, num_points=256)
td = env.reset(seed=0)
pc = td["point_cloud"]
tcp = torch.as_tensor(unwrap_metaworld(env).tcp_center, dtype=pc.dtype)
report.update(
    built={{k: os.environ.get(k) for k in names}},
    context=sys.modules["mujoco"].gl_context.GLContext.__module__,
    finite=bool(torch.isfinite(pc).all()),
    valid=int(td["num_valid_points"]),
    spread=pc.std(0).tolist(),
    gripper_gap=float((pc - tcp).norm(dim=1).min()),
)
env.close()
print("REPORT " + json.dumps(report))
"""


def run_fresh(env_vars: dict[str, str]) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in VARS and k != "DISPLAY"}
    env.update(env_vars)
    out = subprocess.run([sys.executable, "-c", SCRIPT.format(names=VARS)], env=env,
                         capture_output=True, text=True, timeout=300)
    lines = [line for line in out.stdout.splitlines() if line.startswith("REPORT ")]
    assert out.returncode == 0 and lines, (
        f"exit {out.returncode}\nstdout: {out.stdout[-2000:]}\nstderr: {out.stderr[-3000:]}"
    )
    return json.loads(lines[-1][len("REPORT "):])


def assert_real_cloud(report: dict) -> None:
    assert report["finite"] and report["valid"] >= 100, report
    assert min(report["spread"]) > 0.05, report  # a scene, not one plane or one point
    assert report["gripper_gap"] < 0.1, report  # the simulator's gripper is in the cloud


@pytest.mark.mujoco
def test_imports_leave_gl_unset_and_the_env_builder_chooses():
    report = run_fresh({})
    unset = dict.fromkeys(VARS)
    assert report["start"] == unset and report["imported"] == unset  # no import-time choice
    assert report["context_at_import"] == "mujoco.glfw"  # mujoco came first, bound to glfw
    chosen = report["built"]["MUJOCO_GL"]
    assert chosen in gl.BACKENDS and report["built"]["PYOPENGL_PLATFORM"] == chosen
    assert report["built"][gl._PROBED_FLAG] == chosen  # probed, exported for workers
    assert report["context"] == f"mujoco.{chosen}"
    assert_real_cloud(report)


@pytest.mark.mujoco
def test_a_user_value_is_kept_through_imports_and_env_builds():
    user = {"MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    report = run_fresh(user)
    expected = {**dict.fromkeys(VARS), **user}  # never probed: no probe flag
    assert report["start"] == report["imported"] == report["built"] == expected
    assert report["context_at_import"] == report["context"] == "mujoco.osmesa"
    assert_real_cloud(report)
