"""The demonstrations dispatcher (``lift3d_rl.data.demos.sources``): every source gets the same
config checks before any work, and the recipes' loop checks the whole config first."""

from __future__ import annotations

import dataclasses

import pytest

from lift3d_rl.checks import ConfigError
from lift3d_rl.config import CollectConfig, DataConfig, EnvConfig
from lift3d_rl.data import collect_demos
from lift3d_rl.data.demos.sources import collect_each
from lift3d_rl.data.signature import demo_source

BAD = {"train_episodes": 0, "min_success_steps": 500}  # 500 > Adroit's 200-step horizon


def test_minari_sourced_demos_are_validated_like_scripted_ones(tmp_path, monkeypatch):
    def no_import(*args, **kwargs):
        raise AssertionError("the Minari importer ran before the config was checked")

    monkeypatch.setattr("lift3d_rl.data.demos.minari.import_minari_demos", no_import)
    env_cfg = EnvConfig(suite="adroit", task="door")
    data_cfg = DataConfig(root=str(tmp_path), **BAD)
    assert demo_source(env_cfg, data_cfg).startswith("D4RL/door/")  # the Minari path
    with pytest.raises(ConfigError) as minari_err:
        collect_demos(env_cfg, data_cfg)
    assert "data.train_episodes=0: must be >= 1" in str(minari_err.value)
    assert "data.min_success_steps=500: more than the 200 steps" in str(minari_err.value)
    assert not list(tmp_path.iterdir())  # nothing written

    scripted = dataclasses.replace(data_cfg, source="scripted")
    with pytest.raises(ConfigError) as scripted_err:  # the same checks on the scripted path
        collect_demos(env_cfg, scripted)
    assert set(minari_err.value.problems) <= set(scripted_err.value.problems)


def test_valid_minari_config_reaches_the_importer(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr("lift3d_rl.data.demos.minari.import_minari_demos",
                        lambda env_cfg, data_cfg, **kw: calls.append(env_cfg.task) or tmp_path)
    assert collect_demos(EnvConfig(suite="adroit", task="pen"), DataConfig(root=str(tmp_path)))\
        == tmp_path
    assert calls == ["pen"]


def test_collect_each_checks_the_whole_config_before_any_dataset(tmp_path):
    calls = []
    cfg = CollectConfig(env=EnvConfig(suite="adroit", task="door"),
                        data=DataConfig(root=str(tmp_path), train_episodes=0),
                        tasks=["door", "pen"])
    with pytest.raises(ConfigError, match="data.train_episodes=0"):
        list(collect_each(cfg, collect=lambda *a, **k: calls.append(a)))
    assert calls == []
    ok = dataclasses.replace(cfg, data=DataConfig(root=str(tmp_path)), cameras=["vil_camera"])
    paths = list(collect_each(ok, collect=lambda env_cfg, data_cfg, **kw: env_cfg.task))
    assert paths == ["door", "pen"]
