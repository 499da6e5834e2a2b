"""Config schemas: every field is read somewhere, and hydra rejects typos and bad types."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from lift3d_rl import config

ROOT = Path(__file__).resolve().parents[1]
# Shorthands that collect.yaml maps onto other fields by interpolation.
YAML_ALIASES = {("CollectConfig", "task"), ("CollectConfig", "camera"),
                ("CollectConfig", "episodes"), ("CollectConfig", "seed")}  # fmt: skip


def _schemas() -> list[type]:
    return [
        obj
        for obj in vars(config).values()
        if dataclasses.is_dataclass(obj) and obj.__module__.startswith(config.__name__ + ".")
    ]


def _code() -> str:
    schemas = ROOT / "src" / "lift3d_rl" / "config"
    files = [p for p in (ROOT / "src" / "lift3d_rl").rglob("*.py") if schemas not in p.parents]
    files += list((ROOT / "recipes").glob("*.py"))
    return "\n".join(p.read_text() for p in files)


@pytest.mark.parametrize("schema", _schemas(), ids=lambda s: s.__name__)
def test_every_field_is_read(schema):
    code = _code()
    unread = [
        f.name
        for f in dataclasses.fields(schema)
        if (schema.__name__, f.name) not in YAML_ALIASES
        and not re.search(rf"\.{f.name}\b|[\"']{f.name}[\"']", code)
    ]
    assert not unread, f"{schema.__name__} fields nobody reads: {unread}"


def test_collect_aliases_are_interpolated():
    text = (ROOT / "recipes" / "conf" / "collect.yaml").read_text()
    for _, name in YAML_ALIASES:
        assert "${" + name + "}" in text


def test_hydra_rejects_typos_and_bad_types():
    from hydra import compose, initialize_config_dir
    from hydra.errors import ConfigCompositionException

    config.register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "conf"), version_base="1.3"):
        with pytest.raises(ConfigCompositionException, match="nmu_points"):
            compose("quickstart", overrides=["env.nmu_points=3"])
        with pytest.raises(ConfigCompositionException, match="num_points"):
            compose("quickstart", overrides=["env.num_points=lots"])


@pytest.mark.parametrize("suite", ["metaworld", "adroit"])
def test_recipe_env_group_matches_the_benchmark_definition(suite):
    import yaml

    from lift3d_rl.envs.benchmark import load_benchmark

    group = yaml.safe_load((ROOT / "recipes" / "conf" / "env" / f"{suite}.yaml").read_text())
    bench = load_benchmark(suite)
    assert group["suite"] == suite
    assert {k: v for k, v in group.items() if k not in ("task", "suite")} == bench["env"]
    assert group["task"] in bench["tasks"] and group["camera"] in bench["cameras"]
    config.register_configs()
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    name = {"metaworld": "paper", "adroit": "adroit"}[suite]
    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "conf"), version_base="1.3"):
        paper = OmegaConf.to_object(compose(name))
        quick = OmegaConf.to_object(compose("quickstart"))
    assert paper.env.suite == suite
    for key, value in bench["env"].items():
        assert getattr(paper.env, key) == value, key
    if suite == "metaworld":
        assert (quick.env.image_size, quick.env.num_points) == (128, 512)
        assert quick.env.crop_low == bench["env"]["crop_low"]
    else:  # per-task values are left to the suite
        assert paper.env.crop_low is None and paper.env.max_episode_steps is None


def test_the_schemas_live_in_the_config_package_only():
    """One home: every dataclass the recipes compose is exported by ``lift3d_rl.config``."""
    names = {s.__name__ for s in _schemas()}
    assert {"OfflineBCConfig", "EvalRunConfig", "EnvOverrides"} <= names
    assert set(config.SCHEMAS.values()) <= set(_schemas())
    assert set(config.__all__) >= names


def test_env_overrides_mirror_env_config():
    """``EnvOverrides`` is written out: the same fields as ``EnvConfig``, in its order, each
    one's type made optional (``None``: the checkpoint's value), every default ``None``."""
    import typing

    env = typing.get_type_hints(config.EnvConfig)
    over = typing.get_type_hints(config.EnvOverrides)
    assert [f.name for f in dataclasses.fields(config.EnvOverrides)] == [
        f.name for f in dataclasses.fields(config.EnvConfig)]
    for name, hint in env.items():  # Any (task, camera) takes None as it is
        want = hint if hint is typing.Any else typing.Optional[hint]  # noqa: UP045
        assert over[name] == want, name
    assert all(f.default is None for f in dataclasses.fields(config.EnvOverrides))


def test_one_registration_stores_every_schema_and_the_resolver():
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    config.register_configs()
    config.register_configs()  # idempotent: every recipe and test may call it
    repo = ConfigStore.instance().repo
    assert {f"{name}.yaml" for name in config.SCHEMAS} <= set(repo)
    assert OmegaConf.has_resolver(config.OUTPUT_DIR_RESOLVER)
    cfg = OmegaConf.create({"d": "${lift3d_output_dir:out/run1,null,runs/x}"})
    assert cfg.d == "out/run1"


def test_the_schemas_import_without_hydra():
    code = ("import sys; import lift3d_rl.config; "
            "assert 'hydra' not in sys.modules and 'omegaconf' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT,
                   env={**os.environ, "PYTHONPATH": str(ROOT / "src")})


@pytest.mark.parametrize("schema", ["BCConfig", "OfflineBCConfig"])
def test_an_old_runs_saved_config_still_loads(schema):
    """Checkpoints and run dirs keep configs as plain dicts; one saved before LoRA had its
    own section, before augmentation and perturbed evaluation, with a task list, loads."""
    from omegaconf import OmegaConf

    cls = getattr(config, schema)
    saved = dataclasses.asdict(cls(env=config.EnvConfig(task=["reach", "assembly"])))
    del saved["augment"], saved["eval"]["perturb"]
    encoder = saved["policy"]["encoder"]
    del encoder["lora"], encoder["lifting"], encoder["class_token"], encoder["use_color"]
    encoder |= {"lora_rank": 2, "lora_alpha": 1.0, "lora_dropout": 0.25}
    cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(cls),
                                              config.upgrade_config_dict(saved)))
    assert type(cfg) is cls and cfg.env.tasks == ("reach", "assembly")
    assert (cfg.policy.encoder.lora.rank, cfg.policy.encoder.lora.dropout) == (2, 0.25)
    assert cfg.policy.encoder.lifting == "mirror" and cfg.augment == config.AugmentConfig()
