"""DDP on CPU: 2 processes with gloo train the toy task through ``train(cfg)``."""

from __future__ import annotations

import os
import socket

import pytest
import torch
import torch.multiprocessing as mp
from test_training_toys import make_toy_env, tiny_bc_config, toy_data_factory, toy_policy_factory

from lift3d_rl import metrics as M
from lift3d_rl.runs import RunDir, load_checkpoint
from lift3d_rl.training.logger import read_metrics_csv


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, tmp: str) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    from lift3d_rl.training import distributed, train

    cfg = tiny_bc_config(__import__("pathlib").Path(tmp), **{"eval.episodes": 5,
                                                             "eval.videos": 0})
    captured = {}

    def policy_factory(c):
        captured["policy"] = toy_policy_factory(c)
        return captured["policy"]

    summary = train(cfg, env_factory=make_toy_env, policy_factory=policy_factory,
                    data_factory=toy_data_factory)
    torch.save({"params": captured["policy"].state_dict(), "summary": summary},
               os.path.join(tmp, f"rank{rank}.pt"))
    distributed.shutdown()


@pytest.mark.slow
def test_ddp_two_ranks_gloo(tmp_path):
    mp.spawn(_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    for k in r0["params"]:
        assert torch.equal(r0["params"][k], r1["params"][k]), k  # ranks stay in sync
    assert r0["summary"] == r1["summary"] and r0["summary"]["world_size"] == 2
    run = RunDir(tmp_path / "run")
    saved = load_checkpoint(run.last)["model"]
    for k in saved:
        assert torch.equal(saved[k], r0["params"][k])
    rows = read_metrics_csv(run.metrics)
    # 60 samples -> 30 per rank -> 4 steps per epoch (batch 8, last partial batch of 6)
    assert [r[M.STEP] for r in rows] == [4, 8]
    assert all(r[M.EVAL_NUM_EPISODES] == 5 for r in rows)  # episodes split and gathered
