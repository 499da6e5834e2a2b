"""Loggers: none/csv/wandb (offline without credentials, no WANDB_MODE leak), metrics CSV."""

from __future__ import annotations

import os

import pytest

from lift3d_rl.config import LoggerConfig
from lift3d_rl.training import make_logger
from lift3d_rl.training import metrics as M
from lift3d_rl.training.logger import MetricsCSV, log_metrics, read_metrics_csv, wandb_mode
from lift3d_rl.training.plots import plot_success_curve


@pytest.fixture
def no_wandb_credentials(monkeypatch, tmp_path):
    for var in ("WANDB_API_KEY", "WANDB_MODE"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("NETRC", str(tmp_path / "netrc"))


def test_wandb_mode_follows_credentials(no_wandb_credentials, monkeypatch, tmp_path):
    assert wandb_mode() == "offline"
    (tmp_path / "netrc").write_text("machine api.wandb.ai login user password abc\n")
    assert wandb_mode() == "online"
    monkeypatch.setenv("WANDB_MODE", "disabled")
    assert wandb_mode() == "disabled"


def test_none_and_csv_backends(tmp_path):
    assert make_logger(LoggerConfig(backend="none"), tmp_path) is None
    log_metrics(None, {M.TRAIN_LOSS: 1.0}, step=0)  # no-op
    # csv: the run's metrics.csv is the CSV log; no second, header-less copy per metric
    assert make_logger(LoggerConfig(backend="csv", exp_name="x"), tmp_path) is None
    assert not list(tmp_path.rglob("*.csv"))
    with pytest.raises(ValueError, match=r"expected one of \('csv', 'wandb', 'none'\)"):
        make_logger(LoggerConfig(backend="tensorboardd"), tmp_path)


@pytest.mark.slow
def test_wandb_offline_without_account(no_wandb_credentials, tmp_path):
    logger = make_logger(LoggerConfig(backend="wandb", exp_name="t"), tmp_path,
                         run_id="abc123")
    log_metrics(logger, {M.TRAIN_LOSS: 0.5}, step=1)
    assert logger.experiment.id == "abc123"  # a resumed run continues its wandb run
    logger.experiment.finish()
    assert "WANDB_MODE" not in os.environ  # nothing leaks into later runs
    assert list((tmp_path / "wandb").glob("offline-run-*"))


def test_metrics_csv_and_plot(tmp_path):
    csv = MetricsCSV(tmp_path / "metrics.csv")
    csv.append({M.EPOCH: 1, M.STEP: 10, M.TRAIN_LOSS: 0.3})
    csv.append({M.EPOCH: 2, M.STEP: 20, M.TRAIN_LOSS: 0.2, M.EVAL_SUCCESS_RATE: 0.4,
                M.VAL_LOSS: 0.25})
    rows = read_metrics_csv(tmp_path / "metrics.csv")
    assert rows == [{M.EPOCH: 1, M.STEP: 10, M.TRAIN_LOSS: 0.3},
                    {M.EPOCH: 2, M.STEP: 20, M.TRAIN_LOSS: 0.2, M.EVAL_SUCCESS_RATE: 0.4,
                     M.VAL_LOSS: 0.25}]
    with pytest.raises(ValueError, match="metrics.py"):
        csv.append({"train/lsos": 1.0})
    png = plot_success_curve(rows, tmp_path / "s.png", title="t")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
