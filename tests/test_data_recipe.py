"""The collect recipe: its YAML composes against the schema and its loop covers task x camera."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from lift3d_rl.config import CollectConfig

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def load_recipe():
    spec = importlib.util.spec_from_file_location(
        "collect_metaworld", RECIPES / "collect_metaworld.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # registers the schemas
    return module


def compose_cfg(overrides: list[str]) -> CollectConfig:
    with initialize_config_dir(config_dir=str(RECIPES / "conf"), version_base="1.3"):
        cfg = compose("collect", overrides=overrides)
    return OmegaConf.to_object(cfg)


def test_yaml_defaults_are_paper_defaults():
    load_recipe()
    cfg = compose_cfg([])
    assert isinstance(cfg, CollectConfig)
    assert (cfg.data.train_episodes, cfg.data.val_episodes, cfg.data.min_success_steps) == (
        25,
        5,
        5,
    )
    assert cfg.env.max_episode_steps == 200 and cfg.data.val_seed_start == 10_000
    with pytest.raises(Exception, match="nmu_points"):
        compose_cfg(["env.nmu_points=3"])


def test_shorthands_set_env_and_data_fields():
    load_recipe()
    cfg = compose_cfg(["task=reach", "camera=corner2", "episodes=3", "seed=7"])
    assert (cfg.env.task, cfg.env.camera) == ("reach", "corner2")
    assert (cfg.data.train_episodes, cfg.data.train_seed_start) == (3, 7)
    full = compose_cfg(["env.task=hammer"])  # the full key still wins over the shorthand
    assert (full.env.task, full.env.camera, full.data.train_episodes) == ("hammer", "corner", 25)


def test_recipe_loops_over_tasks_and_cameras(tmp_path, monkeypatch):
    recipe = load_recipe()
    calls = []

    def fake_collect(env_cfg, data_cfg, *, overwrite, progress):
        calls.append((env_cfg.task, env_cfg.camera, data_cfg.root, overwrite, progress))
        return tmp_path / f"{env_cfg.task}_{env_cfg.camera}"

    monkeypatch.setattr(recipe, "collect_demos", fake_collect)
    monkeypatch.setattr(recipe, "read_metadata", lambda p: {"task": "t", "camera": "c"})
    cfg = compose_cfg(
        [
            "tasks=[reach,button-press]",
            "cameras=[corner,corner2]",
            "data.root=rel/demos",
            "overwrite=true",
            "progress=false",
        ]
    )
    monkeypatch.chdir(tmp_path)
    paths = recipe.run(cfg)
    assert [(c[0], c[1]) for c in calls] == [
        ("reach", "corner"),
        ("reach", "corner2"),
        ("button-press", "corner"),
        ("button-press", "corner2"),
    ]
    assert all(Path(c[2]) == tmp_path / "rel" / "demos" and c[3] and not c[4] for c in calls)
    assert len(paths) == 4
