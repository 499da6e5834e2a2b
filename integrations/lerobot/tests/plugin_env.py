"""Run LeRobot (0.6.1, or 0.7.1) with this clone's lift3d_rl and plugin, without installing either.

LeRobot finds plugins by distribution metadata (``importlib.metadata``), so a directory
with a stub ``lerobot_policy_lift3d-*.dist-info`` goes on ``PYTHONPATH`` with the clone's
``src`` and ``integrations/lerobot/src``: a venv reused across clones never points at an
old one (PYTHONPATH comes before the venv's own ``.pth`` entries).
"""

from __future__ import annotations

import importlib.metadata
import os
from pathlib import Path

from packaging.version import Version

ROOT = Path(__file__).resolve().parents[3]
SOURCES = [ROOT / "src", ROOT / "integrations" / "lerobot" / "src"]

# The LeRobot these tests run in (0.6.1: the pin; 0.7.1: the policy side passes, the env does
# not yet, README.md "Tested with"); where the tests differ by version, they read this.
LEROBOT = Version(importlib.metadata.version("lerobot"))
LEROBOT_07 = LEROBOT >= Version("0.7")


def stub_distribution(where: Path, name: str, version: str = "0.1.0") -> Path:
    """A ``<name>-<version>.dist-info`` with just enough metadata to be discovered."""
    info = where / f"{name}-{version}.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    return where


def plugin_env(tmp: Path, *extra: Path, plugins: tuple[str, ...] = ("lerobot_policy_lift3d",)
               ) -> dict[str, str]:
    """``os.environ`` plus the PYTHONPATH that makes LeRobot import our plugins."""
    stubs = tmp / "dists"
    for name in plugins:
        stub_distribution(stubs, name)
    path = [str(stubs), *map(str, SOURCES), *map(str, extra)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path), "HF_HUB_OFFLINE": "1",
           "HF_DATASETS_OFFLINE": "1", "WANDB_MODE": "disabled", "TOKENIZERS_PARALLELISM": "false",
           "OMP_NUM_THREADS": "2", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("PYTHONHOME", None)
    return env
