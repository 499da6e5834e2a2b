"""The LeRobot policy plugin (``integrations/lerobot``, distribution ``lerobot_policy_lift3d``).

The plugin runs inside LeRobot 0.6.1 (its pin; the policy side also passes on 0.7.1, the
env's lerobot-eval test skips there), which needs Python >= 3.12 and its own pins, so its
tests (``integrations/lerobot/tests``) run in the LeRobot venv that
``scripts/lerobot_venv.sh`` builds once outside the clone (LeRobot 0.6.1 plus lift3d_rl's
dependencies), and again in the LeRobot 0.7.1 one
(``LIFT3D_LEROBOT_VERSION=0.7.1 scripts/lerobot_venv.sh``, never built by default), with this
clone's ``src`` and ``integrations/lerobot/src`` on PYTHONPATH: nothing of the clone is
installed there. Without a venv its runs skip, saying how to build it. Here, in lift3d_rl's
own environment, only the separation is checked: lift3d_rl never imports the plugin or
LeRobot.
"""

from __future__ import annotations

import ast
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "integrations" / "lerobot"


def test_lift3d_rl_never_imports_lerobot_or_the_plugin():
    bad = []
    for path in sorted((ROOT / "src" / "lift3d_rl").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                     else [])
            bad += [f"{path.relative_to(ROOT)}:{node.lineno} {n}" for n in names
                    if n.split(".")[0] in ("lerobot", "lerobot_policy_lift3d")]
    assert not bad, bad


def test_plugin_distribution_is_named_as_lerobot_discovers_it():
    import tomllib

    project = tomllib.loads((PLUGIN / "pyproject.toml").read_text())["project"]
    assert project["name"] == "lerobot_policy_lift3d"  # underscores: = the import name
    assert (PLUGIN / "src" / "lerobot_policy_lift3d" / "__init__.py").is_file()
    for module in ("configuration_lift3d", "modeling_lift3d", "processor_lift3d"):
        # LeRobot's factory derives modeling_*/processor_* from the configuration_* module
        assert (PLUGIN / "src" / "lerobot_policy_lift3d" / f"{module}.py").is_file()


# the LeRobot versions the plugin is tested with (its pin: >=0.6.1,<0.7; 0.7.1 for the port)
LEROBOT_VERSIONS = ["0.6.1", "0.7.1"]


@pytest.fixture(params=LEROBOT_VERSIONS)
def lerobot_version(request) -> str:
    return request.param


def _plugin_python(version: str) -> str:
    found = subprocess.run([str(ROOT / "scripts" / "lerobot_venv.sh"), "--print-python",
                            "--plugin"], capture_output=True, text=True,
                           env={**os.environ, "LIFT3D_LEROBOT_VERSION": version})
    if found.returncode != 0:
        build = ("scripts/lerobot_venv.sh" if version == "0.6.1" else
                 f"LIFT3D_LEROBOT_VERSION={version} scripts/lerobot_venv.sh")
        pytest.skip(f"{found.stderr.strip()} (build it: {build})")
    return found.stdout.strip()


def _run_plugin_tests(version: str, *select: str) -> None:
    python = _plugin_python(version)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT / "src"), str(PLUGIN / "src")]), "HF_HUB_OFFLINE": "1"}
    # LeRobot's decoders log long tracebacks (torchcodec without FFmpeg, then PyAV): keep
    # pytest's report to the failures themselves
    run = subprocess.run([python, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          "--show-capture=no", "--tb=short", "--rootdir", str(PLUGIN),
                          str(PLUGIN / "tests"), *select],
                         env=env, capture_output=True, text=True, timeout=1800, cwd=PLUGIN)
    tail = (run.stdout[-6000:] + run.stderr[-3000:])
    assert run.returncode == 0, tail


def test_plugin_in_lerobot_clouds_and_config(lerobot_version):
    """Discovery by LeRobot, the processor's clouds vs our importer's, validate_features,
    the async-inference fact."""
    _run_plugin_tests(lerobot_version, "-k", "discovered or processor or validate or async")


def test_plugin_in_lerobot_trains_lift3d_rolls_out_and_converts(lerobot_version):
    """lerobot-train --policy.type=lift3d (tiny backbone, CPU, 40 steps) on a golden
    dataset: the loss falls, LeRobot's checkpoint layout is written; strict from_pretrained
    of that checkpoint acts, tampered weights are refused; lerobot-rollout on a stand-in
    robot sends the policy's actions; the converter goes both ways between our offline run
    and LeRobot's pretrained_model/ with DeployedPolicy.act's action on every frame."""
    _run_plugin_tests(lerobot_version, "-k",
                      "lift3d_loss_falls or pretrained or rollout or converter")


@pytest.mark.slow
def test_plugin_in_lerobot_trains_the_baselines(lerobot_version):
    """The same for lift3d_pointnet and lift3d_dp3."""
    _run_plugin_tests(lerobot_version, "-k", "baselines")


@pytest.mark.mujoco
def test_plugin_in_lerobot_env_plays_our_metaworld_stack(lerobot_version):
    """--env.type=lift3d_metaworld (registered by the plugin) over our MetaWorld stack:
    LeRobot's features; reset(seed) plays our layout seed (the same cloud, state, rewards);
    the scripted expert succeeds at the same step on both (is_success; final_info through
    the vector env lerobot-eval makes)."""
    _run_plugin_tests(lerobot_version, "-k",
                      "env_config_is_registered or layout_seeds or success_ends")


@pytest.mark.slow
@pytest.mark.mujoco
def test_plugin_in_lerobot_eval_matches_our_evaluation(lerobot_version):
    """A tiny MetaWorld BC run converted to LeRobot's pretrained_model/: lerobot-eval
    --env.type=lift3d_metaworld on seeds 100000..100002 gives our collector evaluation's
    per-episode success and return, one env at a time and three in LeRobot's async vector
    env (about 2 min on 2 cores)."""
    _run_plugin_tests(lerobot_version, "-k", "lerobot_eval_matches")
