"""Persistent evaluation workers: started once, same results as fresh ones, nothing left behind."""

from __future__ import annotations

import dataclasses
import multiprocessing

import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModule
from test_training_toys import ToyNet, make_toy_env

from lift3d_rl import keys
from lift3d_rl.config import EnvConfig, EvalConfig
from lift3d_rl.training import evaluate
from lift3d_rl.training.eval_workers import EvalWorkers, active

ENV = EnvConfig(num_points=8, max_episode_steps=10)


class Recorder(torch.nn.Module):
    """ToyNet that keeps every action it returns (the policy runs in this process)."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.net = ToyNet(16)
        self.actions: list[torch.Tensor] = []

    def forward(self, point_cloud, robot_state):
        a = torch.tanh(self.net(point_cloud, robot_state) * 3)
        self.actions.append(a.detach().clone())
        return a


def policy() -> TensorDictModule:
    return TensorDictModule(Recorder(), [keys.POINT_CLOUD, keys.ROBOT_STATE], [keys.ACTION])


def _results(out):
    return [(e["seed"], e["success"], e["return"], e["length"]) for e in out["episodes"]]


def three_evaluations(cfg: EvalConfig, persistent: bool, factory=make_toy_env):
    p = policy()
    outs, starts, workers = [], None, []
    with EvalWorkers(enabled=persistent) as pool:
        for _ in range(3):
            outs.append(_results(evaluate(p, ENV, cfg, env_factory=factory)))
            envs = list(pool._envs.values())
            workers.append([w.pid for e in envs for w in getattr(_base(e), "_workers", [])])
        starts = pool.started
    return outs, torch.cat(p.module.actions), starts, workers


def _base(env):
    return getattr(env, "base_env", env) if type(env).__name__ == "TransformedEnv" else env


@pytest.mark.parametrize("num_envs,mode", [(2, "collector"), (1, "collector"), (1, "loop")])
def test_persistent_serial_workers_replay_exactly_what_fresh_ones_play(num_envs, mode):
    cfg = EvalConfig(episodes=5, seed_start=40, num_envs=num_envs, mode=mode,
                     stop_on_success=True)
    fresh, fresh_actions, _, _ = three_evaluations(cfg, persistent=False)
    kept, kept_actions, starts, _ = three_evaluations(cfg, persistent=True)
    assert starts == 1  # built once, rewound twice
    assert kept == fresh and fresh[0] == fresh[1] == fresh[2]
    assert [s for s, *_ in kept[0]] == list(range(40, 45))
    assert any(ok for _, ok, *_ in kept[0]) or any(r for *_, r, _ in kept[0])
    assert torch.equal(kept_actions, fresh_actions)  # the same actions, step by step


def test_an_env_that_cannot_rewind_gets_fresh_workers_each_time():
    def no_rewind_factory(cfg, *, seed=None, episode_seeds=None):
        env = make_toy_env(cfg, seed=seed, episode_seeds=episode_seeds)
        env.base_env.__class__ = type("NoRewind", (type(env.base_env),),
                                      {"set_episode_seeds": None})
        return env

    cfg = EvalConfig(episodes=4, seed_start=40, num_envs=2)
    kept, kept_actions, starts, _ = three_evaluations(cfg, True, no_rewind_factory)
    fresh, fresh_actions, _, _ = three_evaluations(cfg, False)
    assert starts == 3 and kept == fresh and torch.equal(kept_actions, fresh_actions)


def test_the_pool_is_only_active_inside_its_block_and_closes_on_error():
    assert active() is None
    cfg = EvalConfig(episodes=2, seed_start=40, num_envs=2)
    with pytest.raises(KeyboardInterrupt):
        with EvalWorkers() as pool:
            assert active() is pool
            evaluate(policy(), ENV, cfg, env_factory=make_toy_env)
            (env,) = pool._envs.values()
            raise KeyboardInterrupt  # Ctrl-C during training
    assert active() is None and not pool._envs and env.is_closed
    with EvalWorkers(enabled=False) as off:
        assert active() is None
        evaluate(policy(), ENV, cfg, env_factory=make_toy_env)
        assert off.started == 0


@pytest.mark.parametrize("max_workers,starts", [(3, 2), (2, 3)])
def test_the_least_recently_used_env_is_closed_beyond_max_workers(max_workers, starts):
    two = EvalConfig(episodes=4, seed_start=40, num_envs=2)  # 2 workers
    one = EvalConfig(episodes=2, seed_start=50, num_envs=1)  # 1 worker
    p = policy()
    with EvalWorkers(max_workers=max_workers) as pool:
        first = _results(evaluate(p, ENV, two, env_factory=make_toy_env))
        (kept,) = pool._envs.values()
        evaluate(p, ENV, one, env_factory=make_toy_env)
        assert kept.is_closed == (max_workers == 2)  # 2 + 1 workers do not fit in 2
        assert _results(evaluate(p, ENV, two, env_factory=make_toy_env)) == first
        assert pool.started == starts and sum(k.workers for k in pool._envs) <= max_workers


@pytest.mark.slow
def test_parallel_workers_start_once_match_fresh_ones_and_leave_no_process():
    cfg = EvalConfig(episodes=4, seed_start=40, num_envs=2, parallel=True, stop_on_success=True)
    kept, kept_actions, starts, pids = three_evaluations(cfg, persistent=True)
    assert starts == 1 and len(pids[0]) == 2 and pids[0] == pids[1] == pids[2]
    serial, serial_actions, _, _ = three_evaluations(
        EvalConfig(episodes=4, seed_start=40, num_envs=2, stop_on_success=True), False)
    assert kept == serial and torch.equal(kept_actions, serial_actions)
    alive = {p.pid for p in multiprocessing.active_children()}
    assert not alive & set(pids[0])  # the workers exited when the block ended
    # an error inside the block: the workers are closed too
    p = policy()
    with pytest.raises(RuntimeError, match="boom"):
        with EvalWorkers() as pool:
            evaluate(p, ENV, cfg, env_factory=make_toy_env)
            workers = [w for e in pool._envs.values() for w in _base(e)._workers]
            assert all(w.is_alive() for w in workers)
            raise RuntimeError("boom")
    assert workers and not any(w.is_alive() for w in workers)


# --- the real renderer: MetaWorld --------------------------------------------------------

MW_ENV = EnvConfig(task="button-press", image_size=32, num_points=64, max_episode_steps=60)


class NoisyExpert(torch.nn.Module):
    """MetaWorld's scripted expert plus a term read from the point cloud (so the actions
    depend on every render), recording its actions; it succeeds on some seeds only."""

    def __init__(self) -> None:
        super().__init__()
        from lift3d_rl.data.demos.expert import ScriptedExpert

        torch.manual_seed(0)
        self.noise = torch.nn.Linear(3, 4)
        self.expert = ScriptedExpert("button-press")
        self.actions: list[torch.Tensor] = []

    def forward(self, point_cloud, privileged_state):
        a = (self.expert(privileged_state)
             + 0.2 * torch.tanh(self.noise(point_cloud.mean(-2)))).clamp(-1, 1)
        self.actions.append(a.detach().clone())
        return a


def _mw_evaluations(cfg: EvalConfig, persistent: bool, n: int):
    p = TensorDictModule(NoisyExpert(), [keys.POINT_CLOUD, keys.PRIVILEGED_STATE], [keys.ACTION])
    with EvalWorkers(enabled=persistent) as pool:
        outs = [_results(evaluate(p, MW_ENV, cfg)) for _ in range(n)]
        starts = pool.started
    return outs, torch.cat(p.module.actions), starts


@pytest.mark.mujoco
@pytest.mark.parametrize("num_envs,parallel", [
    (1, False), (2, False), pytest.param(2, True, marks=pytest.mark.slow)])
def test_kept_metaworld_workers_replay_fresh_ones_at_the_second_evaluation(num_envs, parallel):
    # The quickstart's set-up (MetaWorld's depth renderer, a kept env) failed at its second
    # evaluation with "render cannot be called after close" (MujocoDepthRender.clone).
    cfg = EvalConfig(episodes=2, num_envs=num_envs, parallel=parallel, stop_on_success=True)
    (fresh,), fresh_actions, _ = _mw_evaluations(cfg, persistent=False, n=1)
    kept, kept_actions, starts = _mw_evaluations(cfg, persistent=True, n=2)
    assert starts == 1 and kept == [fresh, fresh]
    assert [ok for _, ok, *_ in fresh] == [True, False]  # a success and a failure
    assert torch.equal(kept_actions, torch.cat([fresh_actions, fresh_actions]))


@pytest.mark.mujoco
def test_videos_reuse_the_kept_single_env_with_the_frames_of_a_video_env(monkeypatch, tmp_path):
    from lift3d_rl.envs import make_env
    from lift3d_rl.training import video

    films: list = []
    monkeypatch.setattr(video, "write_mp4", lambda frames, path, fps: films.append(frames) or path)
    builds: list = []

    def factory(cfg, **kw):
        builds.append(cfg.render_rgb)
        return make_env(cfg, **kw)

    env = dataclasses.replace(MW_ENV, max_episode_steps=12)
    cfg = EvalConfig(episodes=1, num_envs=1, stop_on_success=True)
    p = TensorDictModule(NoisyExpert(), [keys.POINT_CLOUD, keys.PRIVILEGED_STATE], [keys.ACTION])
    fresh_paths = video.record_videos(p, env, [100001, 100000], tmp_path, env_factory=factory)
    assert builds == [True]  # outside a pool: a video env of its own, rendering RGB
    fresh_actions = torch.cat(p.module.actions)
    p.module.actions.clear()
    with EvalWorkers() as pool:
        first = _results(evaluate(p, env, cfg, env_factory=factory))
        p.module.actions.clear()
        kept_paths = video.record_videos(p, env, [100001, 100000], tmp_path, env_factory=factory)
        kept_actions = torch.cat(p.module.actions)
        again = _results(evaluate(p, env, cfg, env_factory=factory))  # rewound after it
        assert pool.started == 1
    assert builds == [True, False]  # the videos were filmed on the kept eval env
    assert kept_paths == fresh_paths and len(films) == 4
    for a, b in zip(films[:2], films[2:], strict=True):
        assert a.shape[0] == 13 and np.array_equal(a, b)  # reset + 12 steps
    assert torch.equal(kept_actions, fresh_actions) and again == first
