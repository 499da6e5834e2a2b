"""Run directories: never reused by accident, unique defaults, locks, resume=auto; and the
generic loop (:func:`lift3d_rl.training.fit`) driving an objective that is not BC."""

from __future__ import annotations

import json

import pytest
import torch
from tensordict import TensorDict
from test_training_toys import make_toy_env, tiny_bc_config, toy_data_factory, toy_policy_factory

from lift3d_rl.config import LoggerConfig, OptimConfig, RunConfig
from lift3d_rl.runs import RunDir, RunDirError, load_checkpoint
from lift3d_rl.training import GradientStep, Objective, claim_run_dir, fit, make_optimizer, train
from lift3d_rl.training.claim import default_run_root
from lift3d_rl.training.logger import read_metrics_csv

TOYS = dict(env_factory=make_toy_env, policy_factory=toy_policy_factory,
            data_factory=toy_data_factory)
QUICK = {"optim.max_steps": 2, "eval.episodes": 1, "eval.videos": 0}


def test_a_finished_run_dir_is_not_overwritten(tmp_path):
    cfg = tiny_bc_config(tmp_path, **QUICK)
    train(cfg, **TOYS)
    run = RunDir(cfg.run_dir)
    before = {p: p.read_bytes() for p in (run.last, run.metrics, run.summary)}
    cfg.seed = 1
    with pytest.raises(RunDirError, match=r"already holds a run.*resume=.*overwrite=true"):
        train(cfg, **TOYS)
    assert all(p.read_bytes() == b for p, b in before.items())


def test_overwrite_true_replaces_the_run(tmp_path):
    cfg = tiny_bc_config(tmp_path, **QUICK)
    train(cfg, **TOYS)
    cfg.seed, cfg.overwrite = 1, True
    out = train(cfg, **TOYS)
    assert out["seed"] == 1 and json.loads(RunDir(cfg.run_dir).summary.read_text())["seed"] == 1
    assert load_checkpoint(RunDir(cfg.run_dir).last)["config"]["seed"] == 1


def test_resume_auto_starts_resumes_and_skips(tmp_path, monkeypatch):
    cfg = tiny_bc_config(tmp_path, **QUICK)
    cfg.resume = "auto"
    first = train(cfg, **TOYS)  # nothing there: a fresh run
    assert first["steps"] == 2
    run = RunDir(cfg.run_dir)
    mtime = run.last.stat().st_mtime_ns
    assert train(cfg, **TOYS) == json.loads(run.summary.read_text())  # finished: skipped
    assert run.last.stat().st_mtime_ns == mtime
    run.summary.unlink()  # as if killed before the end: resumes from last.pt
    cfg.optim.max_steps = 4
    assert train(cfg, **TOYS)["steps"] == 4
    assert [r["step"] for r in read_metrics_csv(run.metrics)] == [2, 4]


def test_resume_auto_needs_a_run_dir():
    with pytest.raises(ValueError, match="resume=auto needs run_dir"):
        claim_run_dir("auto", None, False, "x")


def test_default_run_dirs_are_unique(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert default_run_root("e") != default_run_root("e")  # microseconds in the name
    run_a, _ = claim_run_dir(None, None, False, "e")
    (run_a.checkpoints).mkdir(parents=True)
    run_a.last.write_bytes(b"x")  # a run wrote results there
    run_a.release()
    monkeypatch.setattr("lift3d_rl.training.claim.default_run_root", lambda name: run_a.root)
    run_b, mode = claim_run_dir(None, None, False, "e")
    assert mode == "fresh" and run_b.root == run_a.root.with_name(run_a.root.name + "-1")
    run_b.release()


def test_a_run_dir_in_use_is_refused(tmp_path):
    run, _ = claim_run_dir(None, str(tmp_path / "r"), False, "e")
    try:
        with pytest.raises(RunDirError, match=r"another process is training .*pid"):
            claim_run_dir(None, str(tmp_path / "r"), False, "e")
    finally:
        run.release()
    again, _ = claim_run_dir(None, str(tmp_path / "r"), False, "e")  # released: usable
    again.release()


class _Regression(Objective):
    """Least squares on fixed data, scored by validation MSE (lower is better)."""

    name = "regression"
    score_key = "val/loss"
    score_mode = "min"
    metric_names = ("val/loss",)

    def __init__(self, optim: OptimConfig) -> None:
        g = torch.Generator().manual_seed(0)
        x = torch.randn(64, 3, generator=g)
        self.train_data = TensorDict(x=x, y=x @ torch.tensor([1.0, -2.0, 0.5]), batch_size=[64])
        self.model = torch.nn.Linear(3, 1)
        self.optimizer = make_optimizer(optim, self.model.parameters())
        self.scheduler = None
        self.batch_size, self.eval_every_epochs = optim.batch_size, 1
        self.step_fn = GradientStep(self.loss, self.optimizer, name="regression")

    def loss(self, batch):
        return TensorDict(loss=((self.model(batch["x"]).squeeze(-1) - batch["y"]) ** 2).mean())

    def update(self, batch, step):
        return self.step_fn(batch, step)

    def evaluate(self, epoch):
        with torch.no_grad():
            return {"val/loss": float(self.loss(self.train_data)["loss"])}


def test_fit_drives_another_objective(tmp_path):
    cfg = RunConfig(optim=OptimConfig(lr=0.05, batch_size=16, epochs=4),
                    logger=LoggerConfig(backend="none"))
    run, _ = claim_run_dir(None, str(tmp_path / "reg"), False, "reg")
    state = fit(cfg, _Regression(cfg.optim), run)
    run.release()
    rows = read_metrics_csv(run.metrics)
    losses = [r["val/loss"] for r in rows]
    assert [r["epoch"] for r in rows] == [1, 2, 3, 4] and losses[-1] < losses[0]
    assert state.best_score == min(losses) and state.num_evals == 4
    assert state.best_epoch == 1 + losses.index(min(losses))
    assert load_checkpoint(run.best)["counters"]["best_score"] == state.best_score
