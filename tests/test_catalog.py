"""``recipes/list.py``: every suite, task, camera, method preset, encoder, backbone, head."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from lift3d_rl.envs.benchmark import benchmark_tasks, load_benchmark
from lift3d_rl.models.backbones import BACKBONES
from lift3d_rl.models.encoders import ENCODERS
from lift3d_rl.models.heads import HEADS
from lift3d_rl.reporting import catalog

REPO = Path(__file__).resolve().parents[1]


def test_listing_names_everything_a_run_accepts(capsys):
    assert catalog.main([]) == 0
    out = capsys.readouterr().out
    for suite in ("metaworld", "adroit"):
        assert f"suite {suite} " in out
        for camera in load_benchmark(suite)["cameras"]:
            assert camera in out
        for task in benchmark_tasks(suite):
            assert task in out, task
    for preset in (REPO / "recipes" / "conf" / "method").glob("*.yaml"):
        assert f"\n  {preset.stem} " in out, preset.stem
    for name in (*ENCODERS, *BACKBONES, *HEADS):
        assert name in out, name
    assert "MetaWorld" in out and "easy (7): button-press" in out


def test_sections_and_a_bad_section(capsys):
    assert catalog.main(["heads"]) == 0
    assert capsys.readouterr().out == f"heads (policy.head.name): {', '.join(HEADS)}\n"
    with pytest.raises(SystemExit):
        catalog.main(["taks"])
    assert "expected any of ['suites'" in capsys.readouterr().err


def test_recipe_runs_from_the_command_line():
    out = subprocess.run([sys.executable, str(REPO / "recipes" / "list.py"), "methods"],
                         capture_output=True, text=True, check=True, cwd=REPO).stdout
    assert "  pointnet " in out and "lift3d/clip_vit_b32" in out
