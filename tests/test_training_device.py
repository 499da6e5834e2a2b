"""The GPU path's switches on CPU: bf16 autocast and torch.compile compose and train; the
device checks name the fix. With a CUDA GPU, ``device=cuda`` runs end to end."""

from __future__ import annotations

import math

import pytest
import torch
from test_training_toys import make_toy_env, tiny_bc_config, toy_data_factory, toy_policy_factory

from lift3d_rl.config import OptimConfig
from lift3d_rl.runs import load_checkpoint
from lift3d_rl.runs.device import resolve_device
from lift3d_rl.training import GradientStep, make_optimizer, train
from lift3d_rl.training.device import autocast, compile_policy
from lift3d_rl.training.evaluate import evaluate
from lift3d_rl.training.logger import read_metrics_csv

TOYS = dict(env_factory=make_toy_env, policy_factory=toy_policy_factory,
            data_factory=toy_data_factory)
QUICK = {"optim.epochs": 2, "eval.episodes": 2, "eval.videos": 0, "eval.num_envs": 1}


def _losses(cfg) -> list[float]:
    return [r["train/loss"] for r in read_metrics_csv(f"{cfg.run_dir}/metrics.csv")]


def test_bf16_autocast_runs_the_forward_in_bf16_and_keeps_fp32_weights():
    torch.manual_seed(0)
    net = torch.nn.Linear(4, 1)
    seen = {}

    def loss_fn(batch):
        y = net(batch["x"])
        seen["dtype"] = y.dtype
        return {"loss": (y - batch["y"]).square().mean()}

    step = GradientStep(loss_fn, make_optimizer(OptimConfig(), net.parameters()),
                        precision="bf16")
    from tensordict import TensorDict

    out = step(TensorDict(x=torch.randn(8, 4), y=torch.randn(8, 1), batch_size=[8]), 0)
    assert seen["dtype"] == torch.bfloat16 and net.weight.dtype == torch.float32
    assert out["loss"].dtype == torch.float32 and math.isfinite(float(out["loss"]))
    with pytest.raises(ValueError, match="precision.*fp32.*bf16"):
        GradientStep(loss_fn, make_optimizer(OptimConfig(), net.parameters()), precision="fp8")


@pytest.mark.parametrize("flags", [
    {"precision": "bf16"},
    pytest.param({"compile": True}, marks=pytest.mark.slow),  # inductor's CPU build: ~30 s
    {"precision": "bf16", "compile": True},
], ids=["bf16", "compile", "bf16+compile"])
def test_bf16_and_compile_train_like_fp32(tmp_path, flags):
    ref = tiny_bc_config(tmp_path / "ref", **QUICK)
    train(ref, **TOYS)
    cfg = tiny_bc_config(tmp_path / "flagged", **QUICK, **flags)
    out = train(cfg, **TOYS)
    assert out["epochs_completed"] == 2 and out["num_evals"] == 2
    a, b = _losses(ref), _losses(cfg)
    assert b[-1] < b[0]  # it trains
    tol = 0.05 if cfg.precision == "bf16" else 1e-4  # compile: same maths, reordered
    assert all(abs(x - y) <= tol * max(abs(x), 1e-3) for x, y in zip(a, b, strict=True)), (a, b)
    # checkpoints keep the plain parameter names (in-place compile, fp32 weights)
    ka = load_checkpoint(f"{ref.run_dir}/checkpoints/last.pt")["model"]
    kb = load_checkpoint(f"{cfg.run_dir}/checkpoints/last.pt")["model"]
    assert list(ka) == list(kb) and all(v.dtype == torch.float32 for v in kb.values())


def test_compiled_policy_evaluates(tmp_path):
    cfg = tiny_bc_config(tmp_path, **QUICK)
    policy = toy_policy_factory(cfg)
    eager = evaluate(policy, cfg.env, cfg.eval, env_factory=make_toy_env)
    assert compile_policy(policy) == 1
    compiled = evaluate(policy, cfg.env, cfg.eval, env_factory=make_toy_env)
    assert [e["length"] for e in compiled["episodes"]] == [e["length"] for e in eager["episodes"]]


def test_bad_precision_and_missing_cuda_name_the_fix(tmp_path):
    with pytest.raises(ValueError, match="precision='fp16'.*fp32"):
        train(tiny_bc_config(tmp_path / "a", precision="fp16"), **TOYS)
    with pytest.raises(ValueError, match="unknown precision"):
        autocast(torch.device("cpu"), "half")
    if not torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="device=cpu"):
            resolve_device("cuda")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_cuda_end_to_end_policy_on_gpu_envs_on_cpu(tmp_path):
    cfg = tiny_bc_config(tmp_path, **QUICK, device="cuda", precision="bf16")
    cfg.eval.num_envs = 2
    out = train(cfg, **TOYS)
    assert out["num_evals"] == 2
    policy = toy_policy_factory(cfg).to("cuda")
    res = evaluate(policy, cfg.env, cfg.eval, env_factory=make_toy_env)
    assert res["eval/num_episodes"] == cfg.eval.episodes
