"""What the console shows: bars on a terminal, one line per epoch/evaluation otherwise."""

from __future__ import annotations

import re

from test_training_toys import make_toy_env, tiny_bc_config, toy_data_factory, toy_policy_factory

from lift3d_rl import console
from lift3d_rl import metrics as M
from lift3d_rl.training import train

TOYS = dict(env_factory=make_toy_env, policy_factory=toy_policy_factory,
            data_factory=toy_data_factory)


def _run(tmp_path, monkeypatch, terminal: bool, **over):
    monkeypatch.setattr(console, "is_terminal", lambda: terminal)
    cfg = tiny_bc_config(tmp_path, **{"eval.episodes": 2, "eval.videos": 0, **over})
    train(cfg, **TOYS)
    return cfg


def test_redirected_output_is_one_line_per_epoch_and_evaluation(tmp_path, monkeypatch, capsys):
    _run(tmp_path, monkeypatch, terminal=False, **{"optim.epochs": 3, "eval.every_epochs": 2})
    out, err = capsys.readouterr()
    lines = [line for line in out.splitlines() if line.startswith("[lift3d_rl] ")]
    assert [re.sub(r" \|.*", "", line) for line in lines] == [
        "[lift3d_rl] run directory " + str(tmp_path / "run"),
        "[lift3d_rl] epoch 1/3", "[lift3d_rl] epoch 2/3", "[lift3d_rl] eval @ epoch 2",
        "[lift3d_rl] epoch 3/3", "[lift3d_rl] eval @ epoch 3"]
    assert all("| loss " in line and " samples/s " in line for line in lines if " epoch " in
               line and "eval" not in line)
    assert "%|" not in err and "\r" not in err  # no progress bars in a log file


def test_terminal_bars_show_loss_lr_throughput_and_end_full(tmp_path, monkeypatch, capsys):
    _run(tmp_path, monkeypatch, terminal=True, **{"optim.epochs": 1})
    err = capsys.readouterr().err
    final = err.replace("\r", "\n").splitlines()
    epochs = [line for line in final if line.startswith("epochs:")]
    assert "1/1" in epochs[-1] and "100%" in epochs[-1]  # not 0/1
    assert "success_rate=" in epochs[-1]
    steps = [line for line in final if line.startswith("epoch 1:")]
    assert any("loss=" in s and "lr=" in s and "samples/s=" in s for s in steps)


def test_summary_lines_name_loss_lr_throughput_and_success():
    row = {M.EPOCH: 3, M.STEP: 120, M.TRAIN_LOSS: 0.0123, M.TRAIN_LR: 1e-4,
           M.TIME_TRAIN_SAMPLES_PER_S: 850.4, M.TIME_EPOCH: 12.06}
    assert console.epoch_line(row, 10) == (
        "epoch 3/10 | step 120 | loss 0.0123 | lr 1.00e-04 | 850 samples/s | 12.1 s")
    row |= {M.EVAL_SUCCESS_RATE: 0.84, M.EVAL_NUM_EPISODES: 25, M.VAL_LOSS: 0.0101}
    line = console.eval_line(row, best=0.88, best_epoch=2, score_key=M.EVAL_SUCCESS_RATE)
    assert line.startswith("eval @ epoch 3 | success 84.0% (21/25) | best 88.0% @ 2 | val loss")


def test_say_prints_once_or_logs_once(capsys, caplog):
    import logging

    console.say("hello")
    assert capsys.readouterr().out == "[lift3d_rl] hello\n"
    root = logging.getLogger()
    handler = logging.StreamHandler()
    root.addHandler(handler)  # as hydra configures it
    try:
        with caplog.at_level(logging.INFO, logger="lift3d_rl"):
            console.say("again")
    finally:
        root.removeHandler(handler)
    assert capsys.readouterr().out == ""
    assert [r.getMessage() for r in caplog.records] == ["again"]


def test_make_policy_reports_once(capsys, caplog):
    import logging

    from lift3d_rl.config import EncoderConfig, EnvConfig, PolicyConfig
    from lift3d_rl.models import make_policy

    cfg = PolicyConfig(encoder=EncoderConfig(name="pointnet_lite"))
    make_policy(cfg, EnvConfig(num_points=64), action_dim=4, state_dim=4)
    out = capsys.readouterr().out
    assert out.count("policy pointnet_lite+") == 1 and "trainable /" in out
    root = logging.getLogger()
    handler = logging.NullHandler()
    root.addHandler(handler)  # logging configured (hydra): logged, not printed as well
    try:
        with caplog.at_level(logging.INFO):
            make_policy(cfg, EnvConfig(num_points=64), action_dim=4, state_dim=4)
    finally:
        root.removeHandler(handler)
    assert "policy" not in capsys.readouterr().out
    assert sum("policy pointnet_lite+" in r.getMessage() for r in caplog.records) == 1
