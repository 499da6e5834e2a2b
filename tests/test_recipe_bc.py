"""The BC recipe through hydra.compose on MetaWorld, with a tiny dataset and policy."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException, MissingConfigException

from lift3d_rl import metrics as M
from lift3d_rl.config import register_configs
from lift3d_rl.runs import RunDir, load_checkpoint
from lift3d_rl.training.logger import read_metrics_csv
from lift3d_rl.training.run import as_bc_config

ROOT = Path(__file__).resolve().parents[1]
CONF = str(ROOT / "recipes" / "conf")

TINY = [
    "env.image_size=128", "env.num_points=256", "env.max_episode_steps=40",
    "data.train_episodes=2", "data.val_episodes=1", "data.min_success_steps=0",
    "policy.encoder.num_tokens=16", "policy.encoder.knn=8", "policy.head.hidden=[32]",
    "optim.max_steps=3", "optim.epochs=1", "optim.batch_size=8",
    "eval.episodes=2", "eval.videos=1", "logger.backend=none",
]


def _recipe(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "recipes" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _compose(name: str, overrides: list[str]):
    register_configs()
    with initialize_config_dir(CONF, version_base="1.3"):
        return compose(name, overrides=overrides)


def test_presets_compose_to_the_schema():
    q = as_bc_config(_compose("quickstart", []))
    assert q.policy.encoder.backbone == "tiny" and not q.policy.encoder.pretrained
    assert q.device == "cpu" and q.logger.backend in ("csv", "none")
    p = as_bc_config(_compose("paper", []))
    assert (p.optim.lr, p.optim.betas, p.optim.schedule) == (1e-3, [0.9, 0.999], "constant")
    assert (p.optim.epochs, p.optim.batch_size) == (100, 16)
    assert (p.eval.every_epochs, p.eval.episodes, p.env.max_episode_steps) == (10, 25, 200)
    assert (p.policy.encoder.backbone, p.policy.encoder.update) == ("clip_vit_b32", "lora")
    assert p.policy.encoder.pretrained


def test_unknown_preset_or_key_is_hydras_error():
    with pytest.raises(MissingConfigException):
        _compose("nonexistent", [])
    with pytest.raises(ConfigCompositionException, match="nmu_points"):
        _compose("quickstart", ["env.nmu_points=3"])


def test_missing_dataset_names_the_collect_command(tmp_path):
    cfg = _compose("quickstart", [*TINY, f"data.root={tmp_path}/none",
                                  "data.collect_if_missing=false", f"run_dir={tmp_path}/r"])
    with pytest.raises(FileNotFoundError, match="collect_metaworld.py"):
        _recipe("bc_metaworld").main(cfg)


@pytest.fixture(scope="session")
def demo_root(tmp_path_factory):
    """2 train + 1 val button-press episodes of 40 steps at 128x128, 256 points."""
    from lift3d_rl.data import ensure_demos

    root = tmp_path_factory.mktemp("demos")
    cfg = as_bc_config(_compose("quickstart", [*TINY, f"data.root={root}"]))
    ensure_demos(cfg.env, cfg.data, progress=False)
    return root


@pytest.fixture(scope="session")
def smoke_run(demo_root, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    cfg = _compose("quickstart", [*TINY, f"data.root={demo_root}", f"run_dir={run_dir}"])
    return run_dir, _recipe("bc_metaworld").main(cfg)


@pytest.mark.mujoco
def test_recipe_smoke_writes_every_output(smoke_run):
    run_dir, summary = smoke_run
    run = RunDir(run_dir)
    for p in (run.config, run.last, run.best, run.metrics, run.plot, run.summary):
        assert p.is_file() and p.stat().st_size > 0, p
    videos = list(run.videos.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
    assert json.loads(run.summary.read_text()) == summary
    assert summary["steps"] == 3 and summary["eval_episodes"] == 2
    assert 0.0 <= summary["last_success_rate"] <= summary["best_success_rate"] <= 1.0
    assert summary["parameters_trainable"] > 0
    rows = read_metrics_csv(run.metrics)
    assert len(rows) == 1 and rows[0][M.EVAL_NUM_EPISODES] == 2
    assert all(k in rows[0] for k in (M.TRAIN_LOSS, M.VAL_LOSS, M.EVAL_SUCCESS_RATE,
                                      M.TIME_EPOCH, M.TIME_EVAL))
    assert load_checkpoint(run.last)["counters"]["step"] == 3


@pytest.mark.mujoco
def test_eval_recipe_on_saved_checkpoint(smoke_run, tmp_path):
    from lift3d_rl.config import EvalRunConfig
    from lift3d_rl.training.evaluate_checkpoint import evaluate_checkpoint

    run_dir, summary = smoke_run
    cfg = EvalRunConfig(checkpoint=str(RunDir(run_dir).best), output=str(tmp_path / "e.json"))
    cfg.eval.episodes = 2
    result = evaluate_checkpoint(cfg)
    assert result[M.EVAL_NUM_EPISODES] == 2
    assert result[M.EVAL_SUCCESS_RATE] == summary["best_success_rate"]  # same seeds, weights
    assert json.loads((tmp_path / "e.json").read_text())[M.EVAL_SUCCESS_RATE] == (
        result[M.EVAL_SUCCESS_RATE])


@pytest.mark.mujoco
def test_eval_recipe_on_another_camera_and_task(smoke_run, tmp_path, capsys):
    from omegaconf import OmegaConf

    from lift3d_rl.training.evaluate_checkpoint import (
        IncompatibleEnvError,
        evaluate_checkpoint,
    )

    run_dir, _ = smoke_run
    register_configs()
    common = [f"checkpoint={run_dir}", "eval.episodes=1", "eval.videos=0",
              f"output={tmp_path / 'e.json'}"]
    with initialize_config_dir(CONF, version_base="1.3"):
        moved = compose("eval", overrides=[*common, "env.camera=corner2", "env.task=reach"])
        bigger = compose("eval", overrides=[*common[:-1], "env.num_points=128",
                                            f"output={tmp_path / 'e2.json'}"])
    result = evaluate_checkpoint(OmegaConf.to_object(moved))
    assert result["evaluated_on"] == {"suite": "metaworld", "task": "reach", "camera": "corner2"}
    assert result["trained_on"] == {"suite": "metaworld", "task": "button-press",
                                    "camera": "corner"}
    assert result[M.EVAL_NUM_EPISODES] == 1
    assert ("trained on metaworld/button-press (camera corner), evaluating on metaworld/reach "
            "(camera corner2)") in capsys.readouterr().out
    refused = r"env\.num_points=128 \(the checkpoint's: 256\)"
    with pytest.raises(IncompatibleEnvError, match=refused):
        evaluate_checkpoint(OmegaConf.to_object(bigger))


@pytest.mark.slow
@pytest.mark.mujoco
def test_recipe_command_line(demo_root, tmp_path):
    cmd = [sys.executable, str(ROOT / "recipes" / "bc_metaworld.py"), *TINY,
           "optim.max_steps=1", "eval.episodes=1", "eval.videos=0",
           f"data.root={demo_root}", f"hydra.run.dir={tmp_path / 'cli'}"]  # outputs there
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    assert json.loads((tmp_path / "cli" / "summary.json").read_text())["steps"] == 1
    assert torch.load(tmp_path / "cli" / "checkpoints" / "last.pt", weights_only=True)
    cmd = [sys.executable, str(ROOT / "recipes" / "eval_metaworld.py"),
           f"checkpoint={tmp_path / 'cli' / 'checkpoints' / 'last.pt'}", "eval.episodes=1",
           f"output={tmp_path / 'eval.json'}", f"hydra.run.dir={tmp_path / 'eval_hydra'}"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads((tmp_path / "eval.json").read_text())
    assert result[M.EVAL_NUM_EPISODES] == 1 and result["step"] == 1


@pytest.mark.mujoco
def test_recipe_resume_equals_straight_run(demo_root, tmp_path):
    main = _recipe("bc_metaworld").main
    common = [*TINY, f"data.root={demo_root}", "eval.episodes=1", "eval.videos=0",
              "optim.epochs=2"]
    main(_compose("quickstart", [*common, "optim.max_steps=4", f"run_dir={tmp_path}/a"]))
    main(_compose("quickstart", [*common, "optim.max_steps=2", f"run_dir={tmp_path}/b"]))
    main(_compose("quickstart", [*common, "optim.max_steps=4", f"resume={tmp_path}/b"]))
    a = load_checkpoint(RunDir(tmp_path / "a").last)
    b = load_checkpoint(RunDir(tmp_path / "b").last)
    assert a["counters"]["step"] == b["counters"]["step"] == 4
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    with pytest.raises(Exception, match="policy.encoder.num_tokens"):
        main(_compose("quickstart", [*common, "policy.encoder.num_tokens=8",
                                     f"resume={tmp_path}/b"]))
