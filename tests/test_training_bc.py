"""BC step, schedule, NaN guard, validation loss, epoch sampler."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from test_training_toys import tiny_bc_config, toy_data_factory, toy_policy_factory

from lift3d_rl import keys
from lift3d_rl.config import OptimConfig
from lift3d_rl.training import (
    BCUpdater,
    EpochSampler,
    GradientStep,
    NonFiniteLossError,
    make_loss,
    make_optimizer,
    make_scheduler,
    validation_loss,
)
from lift3d_rl.training.distributed import DistInfo
from lift3d_rl.training.optim import lr_factor


def _setup(tmp_path, **over):
    cfg = tiny_bc_config(tmp_path, **over)
    torch.manual_seed(0)
    policy = toy_policy_factory(cfg)
    loss = make_loss(policy)
    opt = make_optimizer(cfg.optim, policy.parameters())
    train, val = toy_data_factory(cfg.env, cfg.data)
    return cfg, policy, loss, opt, train, val


def test_update_lowers_training_loss(tmp_path):
    cfg, policy, loss, opt, train, val = _setup(tmp_path)
    upd = BCUpdater(loss, opt, make_scheduler(cfg.optim, opt, 200), grad_clip=1.0)
    before = validation_loss(loss, train, 64)
    for step in range(200):
        out = upd(train[torch.randint(0, len(train), (16,))], step=step)
    assert set(out.keys()) == {"loss", "grad_norm", "lr"}
    assert validation_loss(loss, train, 64) < 0.5 * before
    # the expert target is a plain MSE regression: BCLoss == F.mse_loss
    with torch.no_grad():
        pred = policy(train[:10].clone())[keys.ACTION]
    ref = torch.nn.functional.mse_loss(pred, train[:10][keys.ACTION]).item()
    assert validation_loss(loss, train[:10], 4) == pytest.approx(ref, rel=1e-5)


def test_nan_loss_names_step_and_batch(tmp_path):
    cfg, policy, loss, opt, train, _ = _setup(tmp_path)
    batch = train[:4].clone()
    batch[keys.POINT_CLOUD][0, 0, 0] = float("nan")
    with pytest.raises(NonFiniteLossError, match=r"step 7.*point_cloud.*non_finite=1"):
        BCUpdater(loss, opt)(batch, step=7)


def _regression_step(check_every):
    torch.manual_seed(0)
    net = torch.nn.Linear(3, 1)

    def loss_fn(b):
        return TensorDict(loss=((net(b["x"]).squeeze(-1) - b["y"]) ** 2).mean())

    x = torch.randn(8, 3)
    batch = TensorDict(x=x, y=x.sum(-1), batch_size=[8])
    step = GradientStep(loss_fn, torch.optim.SGD(net.parameters(), lr=0.1), grad_clip=1.0,
                        check_every=check_every)
    return step, batch


def test_the_nan_guard_reads_the_host_only_every_check_every_steps(monkeypatch):
    step, batch = _regression_step(check_every=4)
    reads: list[str] = []
    for name in ("__bool__", "__float__", "item"):  # every way a tensor reaches the host
        real = getattr(torch.Tensor, name)
        monkeypatch.setattr(torch.Tensor, name,
                            lambda t, _r=real, _n=name: reads.append(_n) or _r(t))
    for s in range(3):
        step(batch, step=s)
    assert reads == []  # no host sync on the steps between two checks
    step(batch, step=3)
    assert reads == ["__bool__"]  # one read of the device flag at the 4th step
    monkeypatch.undo()
    bad = batch.clone()
    bad["x"][2, 1] = float("nan")
    step(batch, step=4)
    step(bad, step=5)  # noted on the device, not raised yet
    step(bad, step=6)
    with pytest.raises(NonFiniteLossError,
                       match=r"loss nan at step 5 \(checked steps 4-7\).*'x'.*non_finite=1"):
        step(batch, step=7)
    # the weights took step 5's update (nan); the record restarted after the error
    step(batch, step=8)
    with pytest.raises(NonFiniteLossError, match=r"loss nan at step 8; batch"):
        step.check_finite()  # an explicit check (fit's, before a checkpoint)
    step.check_finite()  # nothing pending
    with pytest.raises(ValueError, match="check_every"):
        _regression_step(check_every=0)


@pytest.mark.parametrize("schedule,warmup,expect", [
    ("constant", 0.0, [1.0, 1.0, 1.0, 1.0]),
    ("constant", 0.5, [0.25, 0.5, 0.75, 1.0]),  # 4 warm-up steps of 8
    ("cosine", 0.0, [1.0, 0.5 * (1 + math.cos(math.pi / 8)), None, None]),
])
def test_lr_schedule(schedule, warmup, expect):
    f = lr_factor(OptimConfig(schedule=schedule, warmup_fraction=warmup), total_steps=8)
    for step, e in enumerate(expect):
        if e is not None:
            assert f(step) == pytest.approx(e)
    if schedule == "cosine":
        assert f(8) == pytest.approx(0.0, abs=1e-12)


def test_bad_optim_config():
    with pytest.raises(ValueError, match="expected one of"):
        lr_factor(OptimConfig(schedule="linear"), 10)
    with pytest.raises(ValueError, match="warmup_fraction"):
        lr_factor(OptimConfig(warmup_fraction=1.0), 10)
    with pytest.raises(ValueError, match="betas"):
        make_optimizer(OptimConfig(betas=[0.9]), [torch.nn.Parameter(torch.zeros(1))])


def test_epoch_sampler_is_seeded_and_shards_disjointly():
    s = EpochSampler(37, 8, seed=3)
    a = torch.cat(list(s.batches(0)))
    assert sorted(a.tolist()) == list(range(37)) and s.steps_per_epoch == 5
    assert torch.equal(a, torch.cat(list(EpochSampler(37, 8, seed=3).batches(0))))
    assert not torch.equal(a, torch.cat(list(s.batches(1))))
    assert torch.equal(torch.cat(list(s.batches(0, skip=2))), a[16:])
    r0 = EpochSampler(37, 8, 3, DistInfo(0, 2)).permutation(0)
    r1 = EpochSampler(37, 8, 3, DistInfo(1, 2)).permutation(0)
    assert len(r0) == len(r1) == 18 and not set(r0.tolist()) & set(r1.tolist())
    assert EpochSampler(17, 8, 0).steps_per_epoch == 2  # trailing batch of one dropped
    with pytest.raises(ValueError, match="too few"):
        EpochSampler(1, 8, 0)
