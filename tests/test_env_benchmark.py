"""The MetaWorld benchmark definition shipped with the package."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from lift3d_rl.config import EnvConfig
from lift3d_rl.envs import CAMERAS, METAWORLD_TASKS, load_benchmark
from lift3d_rl.envs.benchmark import benchmark_tasks

PAPER_GROUPS = {
    "easy": [
        "button-press", "drawer-open", "reach", "handle-pull", "peg-unplug-side", "lever-pull",
        "dial-turn",
    ],
    "medium": ["hammer", "sweep-into", "bin-picking", "push-wall", "box-close"],
    "hard": ["assembly", "hand-insert"],
    "very_hard": ["shelf-place"],
}  # fmt: skip


def test_metaworld_benchmark_is_the_papers_15_tasks_and_two_cameras():
    bench = load_benchmark("metaworld")
    assert bench["groups"] == PAPER_GROUPS
    assert len(bench["tasks"]) == 15 and set(bench["tasks"]) <= set(METAWORLD_TASKS)
    assert bench["cameras"] == ["corner", "corner2"] and set(bench["cameras"]) <= set(CAMERAS)
    assert benchmark_tasks("metaworld", "hard") == ["assembly", "hand-insert"]


def test_benchmark_env_section_is_a_valid_env_config():
    env = load_benchmark()["env"]
    cfg = EnvConfig(**env)
    assert (cfg.image_size, cfg.num_points, cfg.max_episode_steps) == (224, 1024, 200)
    assert all(lo < hi for lo, hi in zip(cfg.crop_low, cfg.crop_high, strict=True))
    assert set(env) <= {f.name for f in dataclasses.fields(EnvConfig)}


def test_unknown_benchmark_and_group_list_valid_names():
    with pytest.raises(ValueError, match="metaworld"):
        load_benchmark("rlbench")
    with pytest.raises(ValueError, match="very_hard"):
        benchmark_tasks("metaworld", "impossible")


def test_the_papers_table6_numbers_reproduce_its_table4_group_means():
    bench = load_benchmark("metaworld")
    rows = bench["paper"]["rows"]
    assert {"PointNet", "PointNet++", "DP3", "Lift3D (CLIP)"} <= set(rows)
    presets = Path(__file__).resolve().parents[1] / "recipes" / "conf" / "method"
    for name, row in rows.items():
        assert set(row["success"]) == set(bench["tasks"]), name
        groups = {g: sum(row["success"][t] for t in ts) / len(ts)
                  for g, ts in bench["groups"].items()}
        groups["mean"] = sum(row["success"].values()) / len(row["success"])
        for g, value in groups.items():  # Table 4 prints one decimal
            assert abs(value - row["groups"][g]) < 0.051, (name, g, value)
        if row["method"] is not None:
            assert (presets / f"{row['method']}.yaml").is_file(), name
    assert rows["PointNet"]["success"]["handle-pull"] == 4
    assert rows["DP3"]["success"]["handle-pull"] == 90
