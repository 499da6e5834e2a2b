"""Evaluating a checkpoint on its own env or another (``recipes/eval_metaworld.py``).

Toy env and policy (no simulator): which env the evaluation builds, what it refuses, what
the result JSON says; the policy is rebuilt without any download.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf
from test_training_rundir import QUICK, TOYS
from test_training_toys import make_toy_env, tiny_bc_config

from lift3d_rl.checks import ConfigError
from lift3d_rl.config import register_configs
from lift3d_rl.runs import RunDir
from lift3d_rl.runs import checkpoint as ckpt
from lift3d_rl.training import train
from lift3d_rl.training.evaluate_checkpoint import (
    EvalRunConfig,
    IncompatibleEnvError,
    evaluate_checkpoint,
)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> RunDir:
    cfg = tiny_bc_config(tmp_path_factory.mktemp("evalrun"), **QUICK)
    train(cfg, **TOYS)
    return RunDir(cfg.run_dir)


class Recorder:
    """``make_env`` stand-in that remembers the configs it was asked for."""

    def __init__(self) -> None:
        self.configs = []

    def __call__(self, cfg, **kw):
        self.configs.append(cfg)
        return make_toy_env(cfg, **kw)


def _eval(run: RunDir, tmp_path: Path, env_factory=None, **env) -> tuple[dict, EvalRunConfig]:
    cfg = EvalRunConfig(checkpoint=str(run.root), output=str(tmp_path / "e.json"))
    cfg.eval.episodes, cfg.eval.videos = 1, 0
    for k, v in env.items():
        setattr(cfg.env, k, v)
    factory = env_factory or make_toy_env
    return evaluate_checkpoint(cfg, env_factory=factory,
                               policy_factory=TOYS["policy_factory"]), cfg


def test_run_directory_evaluates_its_best_checkpoint(run, tmp_path):
    result, _ = _eval(run, tmp_path)
    assert Path(result["checkpoint"]) == run.best
    saved = json.loads((tmp_path / "e.json").read_text())
    where = {"suite": "metaworld", "task": "button-press", "camera": "corner"}
    assert saved["trained_on"] == saved["evaluated_on"] == where
    assert saved["env_overrides"] == {}


def test_run_directory_without_best_names_what_it_holds(run, tmp_path):
    import shutil

    root = tmp_path / "r"
    shutil.copytree(run.root, root, ignore=shutil.ignore_patterns(".lock", "best.pt"))
    cfg = EvalRunConfig(checkpoint=str(root), output=str(tmp_path / "e.json"))
    with pytest.raises(ConfigError, match=r"without checkpoints/best\.pt.*last\.pt"):
        evaluate_checkpoint(cfg, env_factory=make_toy_env, policy_factory=TOYS["policy_factory"])


def test_other_camera_and_task_are_evaluated_and_named(run, tmp_path, capsys):
    envs = Recorder()
    result, _ = _eval(run, tmp_path, envs, camera="corner2", task="reach")
    assert {(c.task, c.camera) for c in envs.configs} == {("button-press", "corner"),
                                                         ("reach", "corner2")}
    assert envs.configs[-1].task == "reach" and envs.configs[-1].camera == "corner2"
    assert result["trained_on"]["camera"] == "corner"
    assert result["evaluated_on"] == {"suite": "metaworld", "task": "reach", "camera": "corner2"}
    assert result["env_overrides"] == {"task": "reach", "camera": "corner2"}
    out = capsys.readouterr().out
    assert ("trained on metaworld/button-press (camera corner), evaluating on "
            "metaworld/reach (camera corner2)") in out


def test_task_change_keeps_the_runs_own_horizon(run, tmp_path):
    """The run set max_episode_steps=20 (not the suite's 200): a new task keeps it."""
    envs = Recorder()
    _eval(run, tmp_path, envs, task="reach")
    assert envs.configs[-1].max_episode_steps == 20


def test_changed_point_count_is_refused_naming_both_values(run, tmp_path):
    with pytest.raises(IncompatibleEnvError,
                       match=r"env\.num_points=16 \(the checkpoint's: 8\).*\(8, 3\).*\(16, 3\)"):
        _eval(run, tmp_path, num_points=16)
    assert not (tmp_path / "e.json").exists()


def test_unknown_task_override_is_a_config_error(run, tmp_path):
    with pytest.raises(ConfigError, match=r"env\.task='rech'.*unknown MetaWorld task"):
        _eval(run, tmp_path, task="rech")


def test_pretrained_run_evaluates_offline_without_cache(tmp_path, monkeypatch):
    """The checkpoint says pretrained=true and names a stage-1 file that is gone: the
    evaluation rebuilds the encoder without either (the weights are in the checkpoint)."""
    from lift3d_rl.runs.policy import make_policy_default

    cfg = tiny_bc_config(tmp_path, **QUICK)
    cfg.env.num_points = 16
    enc = cfg.policy.encoder
    enc.num_tokens, enc.knn, enc.tokenizer_stages = 4, 2, 1
    policy = make_policy_default(cfg, env_factory=make_toy_env)
    saved = dataclasses.asdict(cfg)
    saved["policy"]["encoder"] |= {"pretrained": True, "checkpoint": str(tmp_path / "gone.pt")}
    path = tmp_path / "run" / "checkpoints" / "best.pt"
    import torch

    ckpt.save_checkpoint(path, model=policy, optimizer=torch.optim.Adam(policy.parameters()),
                         scheduler=None, config=saved, counters={"epoch": 1, "step": 2})
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "empty_cache"))
    run_cfg = EvalRunConfig(checkpoint=str(tmp_path / "run"), output=str(tmp_path / "e.json"))
    run_cfg.eval.episodes, run_cfg.eval.videos = 1, 0
    result = evaluate_checkpoint(run_cfg, env_factory=make_toy_env)
    assert result["step"] == 2 and result["eval/num_episodes"] == 1
    assert not (tmp_path / "empty_cache").exists()


def _compose(overrides):
    register_configs()
    with initialize_config_dir(str(ROOT / "recipes" / "conf"), version_base="1.3"):
        return compose("eval", overrides=overrides)


def test_eval_recipe_takes_env_overrides_and_refuses_typos():
    cfg = OmegaConf.to_object(_compose(["checkpoint=x.pt", "env.camera=corner2",
                                        "env.task=reach"]))
    assert (cfg.env.camera, cfg.env.task, cfg.env.num_points) == ("corner2", "reach", None)
    with pytest.raises(ConfigCompositionException, match="camra"):
        _compose(["checkpoint=x.pt", "env.camra=corner2"])


def test_a_task_list_override_evaluates_each_task(run, tmp_path, capsys):
    """A single-task checkpoint evaluated on several tasks: per-task results, not a crash
    in the env checks (the list's shared defaults are resolved first)."""
    result, _ = _eval(run, tmp_path, task=["button-press", "reach"])
    assert result["evaluated_on"]["task"] == ["button-press", "reach"]
    assert "evaluating on metaworld/button-press+reach" in capsys.readouterr().out
    assert result["eval/reach/num_episodes"] == result["eval/button-press/num_episodes"] == 1
    with pytest.raises(ConfigError, match="listed more than once"):
        _eval(run, tmp_path / "again", task=["reach", "reach"])  # e.json is never replaced


def test_output_with_a_trailing_slash_is_a_directory(run, tmp_path):
    """``output=<new dir>/``: the results go inside it (was a JSON file named like it)."""
    cfg = EvalRunConfig(checkpoint=str(run.root), output=str(tmp_path / "results") + "/")
    cfg.eval.episodes, cfg.eval.videos = 1, 0
    result = evaluate_checkpoint(cfg, env_factory=make_toy_env,
                                 policy_factory=TOYS["policy_factory"])
    assert (tmp_path / "results").is_dir()
    written = list((tmp_path / "results").iterdir())
    assert written == [Path(result["output"])]
    assert written[0].name.startswith("best_button-press_corner_") and written[0].suffix == ".json"
    assert json.loads(written[0].read_text())["eval/num_episodes"] == 1
    again = evaluate_checkpoint(cfg, env_factory=make_toy_env,  # an existing directory
                                policy_factory=TOYS["policy_factory"])
    assert Path(again["output"]).parent == tmp_path / "results"
