"""train(cfg) end to end on the toy env: outputs, resume equivalence, resume errors."""

from __future__ import annotations

import json
import re

import pytest
import torch
from test_training_toys import (
    make_toy_env,
    tiny_bc_config,
    toy_data_factory,
    toy_policy_factory,
)

from lift3d_rl import keys
from lift3d_rl import metrics as M
from lift3d_rl.runs import RunDir, load_checkpoint
from lift3d_rl.training import NonFiniteLossError, train
from lift3d_rl.training.logger import read_metrics_csv
from lift3d_rl.weights import CheckpointMismatchError

TOYS = dict(env_factory=make_toy_env, policy_factory=toy_policy_factory,
            data_factory=toy_data_factory)


def test_train_writes_every_output(tmp_path):
    cfg = tiny_bc_config(tmp_path, **{"logger.backend": "csv"})
    out = train(cfg, **TOYS)
    run = RunDir(cfg.run_dir)
    for p in (run.config, run.last, run.best, run.metrics, run.plot, run.summary):
        assert p.is_file() and p.stat().st_size > 0, p
    assert len(list(run.videos.glob("*.mp4"))) == cfg.eval.videos
    # one metrics file per run, with its header (no header-less copies under logs/)
    assert [p.relative_to(run.root) for p in run.root.rglob("*.csv")] == [
        run.metrics.relative_to(run.root)]
    assert run.metrics.read_text().splitlines()[0].startswith(f"{M.EPOCH},{M.STEP},")
    assert not list(run.root.rglob("*.tmp*"))
    summary = json.loads(run.summary.read_text())
    assert summary == json.loads(json.dumps(out))
    assert summary["best_success_rate"] >= summary["last_success_rate"] >= 0.0
    rows = read_metrics_csv(run.metrics)
    steps_per_epoch = -(-3 * 20 // 8)  # 60 samples, last partial batch kept
    assert [r[M.EPOCH] for r in rows] == [1, 2]
    assert rows[-1][M.STEP] == 2 * steps_per_epoch == summary["steps"]
    assert all(M.EVAL_SUCCESS_RATE in r and M.VAL_LOSS in r for r in rows)
    assert summary["best_epoch"] in (1, 2)
    assert summary["parameters_trainable"] == sum(
        p.numel() for p in toy_policy_factory(cfg).parameters())
    best = load_checkpoint(run.best)
    assert best["counters"]["best_score"] == summary["best_success_rate"]
    assert best["config"]["env"]["num_points"] == cfg.env.num_points


def _params(run_dir):
    return load_checkpoint(RunDir(run_dir).last)["model"]


def test_resume_equals_straight_run(tmp_path):
    straight = tiny_bc_config(tmp_path / "a", **{"optim.max_steps": 4, "eval.episodes": 2,
                                                  "eval.videos": 0, "policy.head.dropout": 0.2})
    train(straight, **TOYS)
    part = tiny_bc_config(tmp_path / "b", **{"optim.max_steps": 2, "eval.episodes": 2,
                                              "eval.videos": 0, "policy.head.dropout": 0.2})
    first = train(part, **TOYS)
    assert first["steps"] == 2
    part.optim.max_steps, part.resume = 4, part.run_dir
    second = train(part, **TOYS)
    assert second["steps"] == 4
    a, b = _params(straight.run_dir), _params(part.run_dir)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    oa = load_checkpoint(RunDir(straight.run_dir).last)["optimizer"]["state"]
    ob = load_checkpoint(RunDir(part.run_dir).last)["optimizer"]["state"]
    assert all(torch.equal(oa[i]["exp_avg_sq"], ob[i]["exp_avg_sq"]) for i in oa)
    rows = read_metrics_csv(RunDir(part.run_dir).metrics)
    assert [r[M.STEP] for r in rows] == [2, 4]


def test_crash_mid_epoch_resumes_from_the_periodic_checkpoint(tmp_path, monkeypatch):
    over = {"optim.max_steps": 5, "eval.episodes": 2, "eval.videos": 0,
            "policy.head.dropout": 0.2, "checkpoint_every_steps": 2}
    straight = tiny_bc_config(tmp_path / "a", **over)
    train(straight, **TOYS)

    from lift3d_rl.training.optim import GradientStep

    real_update = GradientStep.update

    def crash_at_step_3(self, batch, step):
        if step == 3:
            raise KeyboardInterrupt("simulated interruption")
        return real_update(self, batch, step)

    crashed = tiny_bc_config(tmp_path / "b", **over)
    monkeypatch.setattr(GradientStep, "__call__", crash_at_step_3)
    with pytest.raises(KeyboardInterrupt):
        train(crashed, **TOYS)
    counters = load_checkpoint(RunDir(crashed.run_dir).last)["counters"]
    assert (counters["step"], counters["step_in_epoch"], counters["epoch"]) == (2, 2, 0)
    monkeypatch.setattr(GradientStep, "__call__", real_update)
    crashed.resume = crashed.run_dir
    assert train(crashed, **TOYS)["steps"] == 5
    a, b = _params(straight.run_dir), _params(crashed.run_dir)
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_resume_with_other_config_or_architecture_fails(tmp_path):
    cfg = tiny_bc_config(tmp_path, **{"optim.max_steps": 1, "eval.episodes": 1,
                                      "eval.videos": 0})
    train(cfg, **TOYS)
    cfg.resume = cfg.run_dir
    cfg.optim.lr = 1.0
    with pytest.raises(CheckpointMismatchError, match=r"optim.lr: checkpoint=0.003 config=1.0"):
        train(cfg, **TOYS)
    cfg.optim.lr = 3e-3
    with pytest.raises(CheckpointMismatchError, match="another architecture.*net.0.weight"):
        train(cfg, env_factory=make_toy_env, data_factory=toy_data_factory,
              policy_factory=lambda c: toy_policy_factory(c, hidden=5))
    cfg.resume = str(tmp_path / "missing")
    with pytest.raises(FileNotFoundError, match="no checkpoints/last.pt"):
        train(cfg, **TOYS)


@pytest.mark.parametrize("key,value,match", [
    ("optim.epochs", 0, "optim.epochs"), ("eval.every_epochs", 0, "eval.every_epochs"),
    ("optim.max_steps", 0, "optim.max_steps"), ("eval.num_envs", 0, "eval.num_envs")])
def test_bad_loop_settings_name_the_option(tmp_path, key, value, match):
    with pytest.raises(ValueError, match=match):
        train(tiny_bc_config(tmp_path, **{key: value}), **TOYS)


def _nan_data(env_cfg, data_cfg):
    train_td, val_td = toy_data_factory(env_cfg, data_cfg)
    train_td[keys.POINT_CLOUD][37, 0, 0] = float("nan")  # one sample of one batch
    return train_td, val_td


@pytest.mark.parametrize("every", [None, 1])
def test_a_nan_loss_stops_the_run_before_any_checkpoint_takes_its_weights(tmp_path, every):
    # the steps check their loss lazily (no host sync per step); fit checks before every
    # checkpoint and at the epoch's end, so the error names the bad step and no file
    # holds the weights it updated
    cfg = tiny_bc_config(tmp_path, **{"eval.videos": 0, "checkpoint_every_steps": every})
    with pytest.raises(NonFiniteLossError, match=r"loss nan at step (\d+).*non_finite=1") as e:
        train(cfg, **{**TOYS, "data_factory": _nan_data})
    bad = int(re.search(r"at step (\d+)", str(e.value)).group(1))
    assert bad == 6  # in the first epoch (8 steps), where the seeded shuffle puts it
    run = RunDir(cfg.run_dir)
    if every is None:  # checked at the epoch's end: all 8 steps, nothing saved
        assert "(checked steps 0-7)" in str(e.value) and not run.last.exists()
    else:  # the last checkpoint is the one before the bad step (6), its weights finite
        saved = load_checkpoint(run.last)
        assert saved["counters"]["step"] == bad
        assert all(torch.isfinite(v).all() for v in saved["model"].values()
                   if v.is_floating_point())
