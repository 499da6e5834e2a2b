"""The MetaWorld benchmark definition shipped with the package."""

from __future__ import annotations

import dataclasses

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
