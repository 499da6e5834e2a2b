"""Compiled vs eager on the tiny Lift3D policy: the BC loss and every gradient agree, on the
cached-index (training) path and the live path; the CUDA-graph mode's options are checked."""

from __future__ import annotations

import pytest
import torch
from test_model_policy import batch, build

from lift3d_rl import keys
from lift3d_rl.config import BCConfig
from lift3d_rl.models.token_cache import attach_token_index
from lift3d_rl.training import make_loss
from lift3d_rl.training.device import compile_policy, static_batches
from lift3d_rl.training.sampler import EpochSampler


def _loss_and_grads(policy, td):
    policy.zero_grad(set_to_none=True)
    out = make_loss(policy)(td.clone())["loss_bc"]
    out.backward()
    return out.detach(), {n: p.grad.clone() for n, p in policy.named_parameters()
                          if p.grad is not None}


def _td(cached: bool, policy):
    td = batch((4,))
    td[keys.ACTION] = torch.rand(4, 4, generator=torch.Generator().manual_seed(3)) * 2 - 1
    if cached:
        attach_token_index(td, policy)
    return td


# slow: dynamo's capture of the whole policy takes 1-3 min on a busy 2-core machine even
# without codegen (aot_eager), inductor's codegen minutes more
@pytest.mark.slow
@pytest.mark.parametrize("cached", [True, False], ids=["cached", "live"])
@pytest.mark.parametrize("compile_kw", [
    {"backend": "aot_eager"},  # dynamo capture + AOTAutograd
    {"mode": "reduce-overhead"},  # inductor codegen; the CUDA-graph mode (plain on CPU)
], ids=["aot_eager", "inductor-reduce-overhead"])
def test_compiled_loss_and_gradients_match_eager(cached, compile_kw):
    eager, compiled = build().train(), build().train()  # same seed: same weights
    assert compile_policy(compiled, **compile_kw) == 3  # tokenize, lifted ViT, head
    td = _td(cached, eager)
    for _ in range(2):  # the second call runs the cached graph
        le, ge = _loss_and_grads(eager, td)
        lc, gc = _loss_and_grads(compiled, td)
        torch.testing.assert_close(lc, le, rtol=1e-4, atol=1e-6)
        assert ge.keys() == gc.keys() and ge
        for name in ge:
            torch.testing.assert_close(gc[name], ge[name], rtol=1e-3, atol=1e-5, msg=name)
    with torch.no_grad():  # the batched evaluation call: another fixed shape
        obs = batch((2,))
        torch.testing.assert_close(compiled.eval()(obs.clone())[keys.ACTION],
                                   eager.eval()(obs.clone())[keys.ACTION], rtol=1e-4, atol=1e-6)


def test_compile_modes_are_checked_and_cuda_graphs_get_one_batch_shape():
    with pytest.raises(ValueError, match="compile_mode 'cudagraph'.*reduce-overhead"):
        compile_policy(build(), "cudagraph")
    cfg = BCConfig(compile=True)
    assert not static_batches(cfg)
    cfg.compile_mode = "reduce-overhead"
    assert static_batches(cfg)
    assert EpochSampler(60, 8, 0).steps_per_epoch == 8  # 7 full + a trailing 4
    assert EpochSampler(60, 8, 0, drop_last=True).steps_per_epoch == 7
    from lift3d_rl.checks import ConfigError
    from lift3d_rl.training.checks import check_bc_config

    with pytest.raises(ConfigError, match="compile_mode"):
        check_bc_config(BCConfig(compile=True, compile_mode="fast"))
