"""Evaluation counting: a scripted policy with known successes gives the known rate."""

from __future__ import annotations

import dataclasses

import pytest
from test_training_toys import always_right_policy, always_right_succeeds, make_toy_env

from lift3d_rl import metrics as M
from lift3d_rl.config import EnvConfig, EvalConfig
from lift3d_rl.training import eval_seeds, evaluate

HORIZON = 12
ENV = EnvConfig(num_points=8, max_episode_steps=HORIZON)
SEEDS = list(range(40, 50))


def expected_rate(seeds):
    return sum(always_right_succeeds(s, HORIZON) for s in seeds) / len(seeds)


@pytest.mark.parametrize(
    "num_envs,mode,stop", [(1, "collector", True), (3, "collector", True),
                           (2, "collector", False), (1, "loop", True)])
def test_scripted_policy_gives_known_rate(num_envs, mode, stop):
    cfg = EvalConfig(episodes=len(SEEDS), seed_start=SEEDS[0], num_envs=num_envs, mode=mode,
                     stop_on_success=stop)
    out = evaluate(always_right_policy(), ENV, cfg, env_factory=make_toy_env)
    rate = expected_rate(SEEDS)
    assert 0.0 < rate < 1.0  # the seed set mixes successes and failures
    assert out[M.EVAL_SUCCESS_RATE] == pytest.approx(rate)
    assert [e["seed"] for e in out["episodes"]] == SEEDS  # exactly the assigned seeds
    assert [e["success"] for e in out["episodes"]] == [
        always_right_succeeds(s, HORIZON) for s in SEEDS]
    assert out[M.EVAL_NUM_EPISODES] == len(SEEDS)
    lengths = [e["length"] for e in out["episodes"]]
    if stop:
        assert min(lengths) < HORIZON  # successes end at their first success
    else:
        assert set(lengths) == {HORIZON}


def test_fast_worker_surplus_is_not_counted():
    # worker 0 plays only quick successes, worker 1 only slow failures: a naive
    # "first N completed trajectories" count would over-represent worker 0
    fast = [s for s in range(200) if always_right_succeeds(s, HORIZON)][:3]
    slow = [s for s in range(200) if not always_right_succeeds(s, HORIZON)][:3]
    seeds = [x for pair in zip(fast, slow, strict=True) for x in pair]
    cfg = EvalConfig(num_envs=2, stop_on_success=True)
    out = evaluate(always_right_policy(), ENV, cfg, seeds=seeds, env_factory=make_toy_env)
    assert out[M.EVAL_SUCCESS_RATE] == pytest.approx(0.5)
    assert sorted(e["seed"] for e in out["episodes"]) == sorted(seeds)


@pytest.mark.slow
def test_parallel_env_matches_serial():
    cfg = EvalConfig(episodes=6, seed_start=SEEDS[0], num_envs=2, parallel=True)
    out = evaluate(always_right_policy(), ENV, cfg, env_factory=make_toy_env)
    assert out[M.EVAL_SUCCESS_RATE] == pytest.approx(expected_rate(SEEDS[:6]))


def test_eval_seeds_and_bad_input():
    assert eval_seeds(EvalConfig(episodes=3, seed_start=7)) == [7, 8, 9]
    with pytest.raises(ValueError, match="eval.episodes"):
        eval_seeds(EvalConfig(episodes=0))
    with pytest.raises(ValueError, match="expected one of"):
        evaluate(always_right_policy(), ENV, dataclasses.replace(EvalConfig(), mode="fast"),
                 env_factory=make_toy_env)


def test_rollouts_use_the_configured_threads_and_restore_them():
    import torch

    from lift3d_rl.training.evaluate import torch_threads

    before = torch.get_num_threads()
    seen = []

    class Probe(torch.nn.Module):
        def forward(self, robot_state):
            seen.append(torch.get_num_threads())
            return torch.ones_like(robot_state)

    from tensordict.nn import TensorDictModule

    from lift3d_rl import keys

    policy = TensorDictModule(Probe(), [keys.ROBOT_STATE], [keys.ACTION])
    evaluate(policy, ENV, EvalConfig(episodes=1, torch_threads=1), env_factory=make_toy_env)
    assert set(seen) == {1} and torch.get_num_threads() == before
    with pytest.raises(ValueError, match="torch_threads"), torch_threads(0):
        pass


def test_parallel_wait_sleeps_until_every_worker_is_done_and_clears_the_flags():
    import multiprocessing as mp
    import threading

    from lift3d_rl.training.evaluate import SharedMemoryParallelEnv

    class Worker:
        def __init__(self, alive=True):
            self.alive = alive

        def is_alive(self):
            return self.alive

    waiter = SharedMemoryParallelEnv.__new__(SharedMemoryParallelEnv)  # no processes
    waiter._use_buffers, waiter.BATCHED_PIPE_TIMEOUT = True, 30.0
    waiter._shm_done_flags, waiter._worker_indices = mp.RawArray("b", 3), [0, 1, 2]
    waiter._workers = [Worker(), Worker(), Worker()]
    done = []

    def finish():
        for i in (2, 0):
            waiter._shm_done_flags[i] = 1
        done.append(True)

    t = threading.Timer(0.05, finish)
    t.start()
    waiter._wait_for_workers(range(0, 3, 2))  # workers 0 and 2, not 1
    assert done and list(waiter._shm_done_flags) == [0, 0, 0]
    waiter._workers[1].alive = False
    waiter._shutdown_workers = lambda: None
    waiter.MAX_SLEEP_S = 1e-3
    with pytest.raises(RuntimeError, match=r"worker 1 \(pid .*exit code .*\) died"):
        waiter._wait_for_workers([1])
