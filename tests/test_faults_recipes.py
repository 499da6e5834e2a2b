"""Hostile-trial findings of the recipes and the training loop: bad options refused before
anything is written, outputs only where the command says, interrupts and faults that keep
what was already computed (toy env, no simulator)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from test_training_offline import _cfg, dataset  # noqa: F401 (the imported-dataset fixture)

from lift3d_rl.checks import ConfigError
from lift3d_rl.config import CameraShiftConfig, EvalConfig, PerturbConfig, register_configs
from lift3d_rl.training.checks import check_eval_config, eval_problems
from lift3d_rl.training.evaluate_checkpoint import register_eval_config
from lift3d_rl.training.offline import (
    check_offline_config,
    register_offline_config,
    train_offline,
)

ROOT = Path(__file__).resolve().parents[1]


def _eval_cfg(overrides: list[str]):
    register_eval_config()
    with initialize_config_dir(str(ROOT / "recipes" / "conf"), version_base="1.3"):
        return OmegaConf.to_object(compose("eval", overrides=["checkpoint=x.pt", *overrides]))


@pytest.mark.parametrize("option, value, limits", [
    ("azimuth", [-400, 400], "[-180, 180]"),
    ("azimuth", [0, 181], "[-180, 180]"),
    ("elevation", [-100, 0], "[-90, 90]"),
    ("distance", [float("nan"), 0.1], "finite"),
])
def test_camera_offsets_beyond_a_real_viewpoint_change_are_refused(option, value, limits):
    problems = eval_problems(EvalConfig(perturb=PerturbConfig(
        camera=CameraShiftConfig(**{option: value}))))
    assert len(problems) == 1 and f"eval.perturb.camera.{option}=" in problems[0]
    assert limits in problems[0], problems[0]


def test_camera_offsets_at_the_limits_are_accepted():
    ok = CameraShiftConfig(azimuth=[-180, 180], elevation=[-90, 90], distance=[-0.1, 0.3])
    assert eval_problems(EvalConfig(perturb=PerturbConfig(camera=ok))) == []


def test_the_recipe_refuses_azimuth_400_before_playing(tmp_path):
    cfg = _eval_cfg(["eval.perturb.camera.azimuth=[-400,400]"])
    with pytest.raises(ConfigError, match=r"eval\.perturb\.camera\.azimuth=\[-400.*-180, 180"):
        check_eval_config(cfg.eval, cfg.device)


@pytest.mark.parametrize("override, name", [
    ("+eval.perturb.blur=3", "eval.perturb.blur"),
    ("+eval.perturb.camera.roll=5", "eval.perturb.camera.roll"),
])
def test_an_unknown_perturbation_factor_is_refused_naming_the_valid_ones(override, name):
    """``+eval.perturb.blur=3`` composed fine and ran unperturbed, recording nothing."""
    cfg = _eval_cfg([override])
    with pytest.raises(ConfigError) as err:
        check_eval_config(cfg.eval, cfg.device)
    text = str(err.value)
    assert f"{name}: unknown option" in text, text
    if name == "eval.perturb.blur":
        for factor in ("camera", "noise", "lighting", "distractors", "layout"):
            assert f"'{factor}'" in text, factor


def _offline_cfg(overrides: list[str]):
    register_configs()
    register_offline_config()
    with initialize_config_dir(str(ROOT / "recipes" / "conf"), version_base="1.3"):
        return OmegaConf.to_object(compose("offline", overrides=overrides))


def test_the_offline_presets_pass_the_up_front_checks():
    check_offline_config(_offline_cfg(["dataset=x"]))
    check_offline_config(_offline_cfg(["dataset=x", "+method=pointnet_lite"]))


@pytest.mark.parametrize("optim, field", [
    ({"epochs": 0}, "optim.epochs=0"),  # exited 0 with no checkpoint, best_val_loss NaN
    ({"lr": -1.0}, "optim.lr=-1.0"),  # failed only after the run directory was claimed
    ({"schedule": "cosine_typo"}, "optim.schedule='cosine_typo'"),
])
def test_offline_bc_refuses_bad_optim_options_before_writing(dataset, tmp_path, optim,  # noqa: F811
                                                             field):
    cfg = _cfg(dataset, tmp_path / "run")
    cfg.optim = dataclasses.replace(cfg.optim, **optim)
    with pytest.raises(ConfigError, match="nothing was run") as err:
        train_offline(cfg)
    assert field in str(err.value), str(err.value)
    assert not (tmp_path / "run").exists()  # no run directory claimed
