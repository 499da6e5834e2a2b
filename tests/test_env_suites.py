"""The suite registry, per-task defaults and the one shared point-cloud stack."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import torch
import yaml

from lift3d_rl import keys
from lift3d_rl.config import BCConfig, EnvConfig, ResolvedEnvConfig
from lift3d_rl.envs import (
    SUITES,
    Suite,
    get_suite,
    load_benchmark,
    make_env,
    make_point_cloud_env,
    make_suite_env,
    resolve_env_config,
)
from lift3d_rl.envs import suite as suite_module
from lift3d_rl.envs.benchmark import BENCHMARKS, benchmark_path
from lift3d_rl.envs.metaworld import MetaWorldGym, make_raw_metaworld
from lift3d_rl.envs.registry import RESOLVED_FIELDS

ROOT = Path(__file__).resolve().parents[1]


def test_the_shared_builder_rejects_unknown_suites_and_fields_before_building():
    with pytest.raises(ValueError, match=r"unknown suite 'rlbench'; expected one of"):
        make_suite_env("rlbench", "reach")
    with pytest.raises(TypeError, match="valid EnvConfig fields are .*'num_points'"):
        make_suite_env("metaworld", "reach", num_point=3)


def test_registry_lists_the_suites_and_rejects_unknown_ones():
    assert sorted(SUITES) == ["adroit", "metaworld"] and set(BENCHMARKS) == set(SUITES)
    assert get_suite("adroit").name == "adroit" and get_suite("metaworld").name == "metaworld"
    with pytest.raises(ValueError, match=r"unknown suite 'rlbench'; expected one of \['adroit', "
                                         r"'metaworld'\] \(set env.suite=...\)"):
        get_suite("rlbench")
    with pytest.raises(ValueError, match="unknown suite"):
        resolve_env_config(EnvConfig(suite="maniskill"))
    with pytest.raises(TypeError, match="must set the class attribute `name: str`"):
        type("Nameless", (Suite,), {"make_gym_env": lambda self, cfg, **kw: None})


def test_per_task_defaults_fill_only_the_unset_fields():
    door = resolve_env_config(EnvConfig(suite="adroit", task="door"))
    pen = resolve_env_config(EnvConfig(suite="adroit", task="pen", crop_low=[0, 0, 0],
                                       crop_high=[1, 1, 1], max_episode_steps=7))
    assert (door.camera, door.max_episode_steps, len(door.robot_state_indices)) == (
        "vil_camera", 200, 27)
    assert (pen.crop_low, pen.max_episode_steps, pen.robot_state_indices) == (
        [0, 0, 0], 7, list(range(24)))  # given values win
    mw = resolve_env_config(EnvConfig(task="toy-task"))  # MetaWorld: task-independent
    assert (mw.camera, mw.robot_state_indices, mw.crop_low) == (
        "corner", [0, 1, 2, 3], [-0.6, 0.25, 0.005])
    with pytest.raises(ValueError, match="unknown adroit task 'drawer'.*'relocate'"):
        resolve_env_config(EnvConfig(suite="adroit", task="drawer"))
    assert resolve_env_config(door) is door  # nothing left to fill



def test_a_resolved_config_is_typed_as_set_and_reads_like_the_plain_one():
    plain = EnvConfig(suite="adroit", task="door")
    door = resolve_env_config(plain)
    assert type(door) is ResolvedEnvConfig and type(plain) is EnvConfig  # plain unchanged
    # exactly the fields a benchmark resolves are required (keyword-only, no default)
    required = [f.name for f in dataclasses.fields(ResolvedEnvConfig) if f.kw_only]
    assert sorted(required) == sorted(RESOLVED_FIELDS)
    with pytest.raises(TypeError, match="crop_low"):
        ResolvedEnvConfig(**{k: v for k, v in dataclasses.asdict(door).items()
                             if k != "crop_low"})
    with pytest.raises(ValueError, match=r"resolve the env config first.*'camera'"):
        ResolvedEnvConfig.of(dataclasses.replace(plain, crop_low=[0, 0, 0]))
    # same fields in the same order, equal both ways to a plain config with those values
    same = EnvConfig(**dataclasses.asdict(door))
    assert list(dataclasses.asdict(door)) == list(dataclasses.asdict(same))
    assert door == same and same == door and door != plain
    assert resolve_env_config(same) == door and type(resolve_env_config(same)) is ResolvedEnvConfig
    assert type(dataclasses.replace(door, task="pen")) is ResolvedEnvConfig
    # a run config holding it still serialises and converts back (run dirs, checkpoints)
    from omegaconf import OmegaConf

    bc = BCConfig(env=door)
    node = OmegaConf.create(OmegaConf.to_yaml(OmegaConf.structured(bc)))
    assert OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(BCConfig), node)).env == door

def test_both_suites_go_through_the_one_stack_builder():
    small = dict(image_size=32, num_points=32)
    envs = [make_env(EnvConfig(task="reach", **small), seed=0),
            make_env(EnvConfig(suite="adroit", task="hammer", **small), seed=0)]
    try:
        stacks = [[type(t).__name__ for t in env.transform] for env in envs]
        assert stacks[0] == stacks[1] == [
            "RenameTransform", "StepCounter", "RobotState", "MujocoDepthRender",
            "DepthToPointCloud",
            "FarthestPointSample", "ExcludeTransform", "LanguageInstruction"]
        for env in envs:
            td = env.reset(seed=1)
            assert td[keys.POINT_CLOUD].shape == (32, 3) and td[keys.SUCCESS].dtype == torch.bool
        assert envs[0].action_spec.shape == (4,) and envs[1].action_spec.shape == (26,)
    finally:
        for env in envs:
            env.close()


class ReachOnlySuite(Suite):
    """A third suite in a few lines: MetaWorld's reach under its own name and defaults."""

    name = "reach-only"

    @property
    def definition(self):
        return {"tasks": ["reach"], "groups": {"all": ["reach"]}, "table": "tasks",
                "env": {"camera": "corner2", "max_episode_steps": 9, "crop_low": [-1, 0, 0.01],
                        "crop_high": [1, 1.5, 1], "robot_state_indices": [0, 1, 2]}}

    def make_gym_env(self, cfg, *, seed, episode_seeds):
        return MetaWorldGym(make_raw_metaworld(cfg.task, seed=seed), episode_seeds)


def test_a_new_suite_is_one_class_plus_one_registry_line(monkeypatch):
    monkeypatch.setitem(SUITES, "reach-only", f"{__name__}:ReachOnlySuite")
    suite_module._suite.cache_clear()
    try:
        cfg = EnvConfig(suite="reach-only", task="reach", image_size=32, num_points=16)
        env = make_env(cfg, seed=0)
        rollout = env.rollout(20)
        env.close()
        assert rollout.shape == (9,)  # the suite's horizon
        assert rollout[keys.ROBOT_STATE].shape == (9, 3) and rollout[keys.POINT_CLOUD].shape == (
            9, 16, 3)
        with pytest.raises(ValueError, match="unknown reach-only task 'push'"):
            make_env(dataclasses.replace(cfg, task="push"))
    finally:
        suite_module._suite.cache_clear()


def test_the_builder_wants_a_resolved_config_and_a_real_camera():
    with pytest.raises(ValueError, match="resolve the env config first"):
        make_point_cloud_env(MetaWorldGym(make_raw_metaworld("reach")), EnvConfig(task="reach"))
    cfg = resolve_env_config(EnvConfig(suite="adroit", task="door", camera="top"))
    with pytest.raises(ValueError, match=r"adroit task 'door': unknown camera 'top'.*vil_camera"):
        make_env(cfg)


@pytest.mark.parametrize("name", sorted(SUITES))
def test_top_level_envs_files_are_the_packaged_definitions(name):
    top = ROOT / "envs" / f"{name}.yaml"
    assert yaml.safe_load(top.read_text()) == yaml.safe_load(benchmark_path(name).read_text())
    bench = load_benchmark(name)
    assert bench["name"] == name and bench["table"] in ("groups", "tasks")
    assert set(bench["env"]) <= {f.name for f in dataclasses.fields(EnvConfig)}
    for task_env in (bench.get("task_env") or {}).values():
        assert set(task_env) <= {f.name for f in dataclasses.fields(EnvConfig)}
    assert {t for g in bench["groups"].values() for t in g} <= set(bench["tasks"])
