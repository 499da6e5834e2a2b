"""Loggers: none/csv/wandb (offline without credentials, no WANDB_MODE leak), metrics CSV."""

from __future__ import annotations

import os

import pytest

from lift3d_rl import metrics as M
from lift3d_rl.config import LoggerConfig
from lift3d_rl.training import make_logger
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


def _wandb_records(path):
    """The protobuf records of an offline ``run-<id>.wandb`` file (LevelDB log blocks)."""
    import struct

    from wandb.proto import wandb_internal_pb2 as pb

    data, block = path.read_bytes(), 32768
    assert data[:4] == b":W&B"
    pos, buf = 7, b""
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # block trailer
            pos += block - pos % block
            continue
        _crc, n, kind = struct.unpack("<IHB", data[pos:pos + 7])
        if pos + 7 + n > len(data):  # still being written
            return
        buf, pos = buf + data[pos + 7:pos + 7 + n], pos + 7 + n
        if kind in (1, 4) and buf:  # FULL or LAST fragment
            record = pb.Record()
            record.ParseFromString(buf)
            buf = b""
            yield record


def test_wandb_run_has_config_name_plot_videos_and_point_clouds(no_wandb_credentials,
                                                                 monkeypatch, tmp_path):
    """A real offline wandb run of the toy training, read back from its files."""
    import json

    from test_training_toys import (
        make_toy_env,
        tiny_bc_config,
        toy_data_factory,
        toy_policy_factory,
    )

    from lift3d_rl.training import train

    monkeypatch.setenv("WANDB_MODE", "offline")
    cfg = tiny_bc_config(tmp_path, **{"logger.backend": "wandb", "eval.episodes": 2,
                                      "seed": 3, "env.camera": "corner2"})
    cfg.policy.method = "toy"
    train(cfg, env_factory=make_toy_env, policy_factory=toy_policy_factory,
          data_factory=toy_data_factory)
    (run_dir,) = (tmp_path / "run" / "wandb").glob("offline-run-*")
    media = run_dir / "files" / "media"
    assert len(list((media / "object3D").rglob("*.pts.json"))) == 2  # one per evaluation
    assert list((media / "images").rglob("success_rate*.png"))
    assert len(list((media / "videos").rglob("seed_100000*.mp4"))) == cfg.eval.videos
    (pts_file,) = sorted((media / "object3D").rglob("*.pts.json"))[:1]
    points = json.loads(pts_file.read_text())
    points = points["points"] if isinstance(points, dict) else points
    assert len(points) == cfg.env.num_points and len(points[0]) == 6  # xyz + rgb by height
    import time

    for _ in range(60):  # wandb-core may still be flushing its log after finish() returns
        records = list(_wandb_records(next(run_dir.glob("run-*.wandb"))))
        if any(r.WhichOneof("record_type") == "exit" for r in records):
            break
        time.sleep(0.5)
    (run,) = [r.run for r in records if r.WhichOneof("record_type") == "run"]
    assert run.display_name == "button-press-corner2-toy-s3"
    assert run.run_group == cfg.logger.exp_name
    config = {i.key: json.loads(i.value_json) for i in run.config.update}
    assert config["env"]["task"] == "button-press" and config["env"]["camera"] == "corner2"
    assert config["seed"] == 3 and config["policy"]["method"] == "toy"
    rows = [{i.key or i.nested_key[0] for i in r.history.item} for r in records
            if r.WhichOneof("record_type") == "history"]
    # one history row per epoch holds all of that epoch's scalars
    assert sum(M.TRAIN_LOSS in row and M.EVAL_SUCCESS_RATE in row for row in rows) == 2
