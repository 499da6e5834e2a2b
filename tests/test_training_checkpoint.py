"""Checkpoints: plain containers, weights_only loading, RNG restore, mismatch errors."""

from __future__ import annotations

import dataclasses
import random

import numpy as np
import pytest
import torch

from lift3d_rl.config import BCConfig
from lift3d_rl.runs.checkpoint import (
    get_rng_state,
    load_checkpoint,
    load_model_state,
    preserve_rng,
    save_checkpoint,
    set_rng_state,
)
from lift3d_rl.training.resume_checks import check_config_matches
from lift3d_rl.weights import CheckpointMismatchError


def _model(width=8):
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Linear(3, width), torch.nn.BatchNorm1d(width),
                               torch.nn.Linear(width, 4))


def test_roundtrip_restores_everything(tmp_path):
    model = _model()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.5 ** s)
    model(torch.randn(4, 3)).sum().backward()
    opt.step()
    sched.step()
    cfg = dataclasses.asdict(BCConfig())
    path = save_checkpoint(tmp_path / "c" / "last.pt", model=model, optimizer=opt,
                           scheduler=sched, config=cfg, counters={"step": 3, "epoch": 1})
    assert [p.name for p in path.parent.iterdir()] == ["last.pt"]  # no temp file left
    payload = torch.load(path, weights_only=True)  # plain containers only
    assert payload["config"] == cfg and payload["counters"]["step"] == 3

    model2 = _model(8)
    with torch.no_grad():
        for p in model2.parameters():
            p.zero_()
    opt2 = torch.optim.Adam(model2.parameters(), lr=1e-3)
    sched2 = torch.optim.lr_scheduler.LambdaLR(opt2, lambda s: 0.5 ** s)
    loaded = load_checkpoint(path)
    load_model_state(model2, loaded["model"])
    opt2.load_state_dict(loaded["optimizer"])
    sched2.load_state_dict(loaded["scheduler"])
    for a, b in zip(model.state_dict().values(), model2.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
    assert opt2.param_groups[0]["lr"] == opt.param_groups[0]["lr"] == 5e-4
    assert opt2.state_dict()["state"][0]["step"] == 1


def test_rng_state_restores_all_streams():
    state = get_rng_state()
    a = (random.random(), np.random.rand(), torch.rand(1).item())
    set_rng_state(state)
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == a
    with preserve_rng():
        torch.rand(5), np.random.rand(3)
    b = (random.random(), np.random.rand(), torch.rand(1).item())
    set_rng_state(state)
    random.random(), np.random.rand(), torch.rand(1)
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == b


def test_architecture_mismatch_names_keys():
    small, big = _model(8), _model(16)
    with pytest.raises(CheckpointMismatchError, match=r"shape mismatch.*0\.weight"):
        load_model_state(big, small.state_dict())
    other = torch.nn.Sequential(torch.nn.Linear(3, 4))
    with pytest.raises(CheckpointMismatchError, match=r"missing in checkpoint.*unexpected"):
        load_model_state(small, other.state_dict() | {"extra.weight": torch.zeros(1)})


def test_config_mismatch_lists_keys_and_allows_resumable_ones():
    saved = dataclasses.asdict(BCConfig())
    cur = dataclasses.asdict(BCConfig())
    cur["optim"]["max_steps"] = 10
    cur["resume"] = "somewhere"
    cur["logger"]["backend"] = "none"
    check_config_matches(saved, cur)  # resumable keys may change
    cur["optim"]["lr"] = 0.5
    cur["env"]["task"] = "drawer-open"
    with pytest.raises(CheckpointMismatchError, match=r"env.task.*\n.*optim.lr"):
        check_config_matches(saved, cur)


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "nope.pt")
    torch.save({"a": 1}, tmp_path / "x.pt")
    with pytest.raises(CheckpointMismatchError, match="not a lift3d_rl checkpoint"):
        load_checkpoint(tmp_path / "x.pt")
