"""Adroit as a second suite: policy sizes from specs, BC smoke run, evaluation counting."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict.nn import TensorDictModule
from torch import nn

from lift3d_rl import keys
from lift3d_rl import metrics as M
from lift3d_rl.config import BCConfig, EncoderConfig, EnvConfig, EvalConfig, register_configs
from lift3d_rl.envs import env_specs, make_env, task_gym
from lift3d_rl.envs.adroit import unwrap_adroit
from lift3d_rl.models.encoders import ENCODERS
from lift3d_rl.runs import RunDir, load_checkpoint
from lift3d_rl.runs.policy import make_policy_default
from lift3d_rl.training import evaluate
from lift3d_rl.training.run import as_bc_config

pytestmark = pytest.mark.mujoco

ROOT = Path(__file__).resolve().parents[1]
IMG, N = 64, 64
TINY = {
    "lift3d": dict(backbone="tiny", num_tokens=16, knn=8, update="full"),
    "image_vit": dict(backbone="tiny", update="full"),
    "r3m": dict(backbone="tiny", update="full"),
    "vc1": dict(backbone="tiny", update="full"),
}


def _adroit(task: str, **kw) -> EnvConfig:
    return EnvConfig(**{"suite": "adroit", "task": task, "image_size": IMG, "num_points": N,
                        **kw})


@pytest.fixture(scope="module")
def door_env():
    """A door env with RGB (for the image encoders) and its first observation."""
    env = make_env(_adroit("door", render_rgb=True), seed=0)
    yield env, env.reset(seed=1)
    env.close()


def _policy(env_cfg: EnvConfig, encoder: str):
    cfg = BCConfig(env=env_cfg)
    cfg.policy.encoder = EncoderConfig(name=encoder, **TINY.get(encoder, {}))
    cfg.policy.head.hidden = [16]
    torch.manual_seed(0)
    return make_policy_default(cfg).eval()


@pytest.mark.parametrize("encoder", sorted(ENCODERS))
def test_policy_sizes_come_from_the_env_specs_for_every_encoder(door_env, encoder):
    env, td = door_env
    specs = env_specs(_adroit("door", render_rgb=True))
    assert (specs.action_dim, specs.state_dim) == (28, 27)  # not MetaWorld's 4 and 4
    with torch.no_grad():
        out = _policy(_adroit("door", render_rgb=True), encoder)(td.clone())
    assert out[keys.ACTION].shape == (28,)
    env.step(out)  # the env takes the policy's action as is


def test_pen_policy_has_pens_sizes():
    cfg = _adroit("pen")
    specs = env_specs(cfg)
    assert (specs.action_dim, specs.state_dim, specs.robot_state_shape) == (24, 24, (24,))
    env = make_env(cfg, seed=0)
    try:
        with torch.no_grad():
            out = _policy(cfg, "lift3d")(env.reset(seed=1))
        assert out[keys.ACTION].shape == (24,)
    finally:
        env.close()


@pytest.fixture(scope="module")
def adroit_run(minari_root, tmp_path_factory):
    """The Adroit recipe (bc_adroit.py, paper preset) for 3 steps on imported toy demos."""
    tmp = tmp_path_factory.mktemp("adroit_bc")
    overrides = [
        f"env.image_size={IMG}", f"env.num_points={N}", "env.max_episode_steps=15",
        "policy.encoder.backbone=tiny", "policy.encoder.pretrained=false",
        "policy.encoder.update=full", "policy.encoder.num_tokens=16", "policy.encoder.knn=8",
        "policy.head.hidden=[32]", f"data.root={tmp / 'demos'}", "data.train_episodes=2",
        "data.val_episodes=1", "data.min_success_steps=0", "data.episode_steps=10",
        "optim.max_steps=3", "optim.epochs=1", "optim.batch_size=8", "eval.episodes=2",
        "eval.videos=0", "logger.backend=none", f"run_dir={tmp / 'run'}",
    ]
    register_configs()
    with initialize_config_dir(str(ROOT / "recipes" / "conf"), version_base="1.3"):
        cfg = compose("adroit", overrides=overrides)
    spec = importlib.util.spec_from_file_location("bc_adroit", ROOT / "recipes" / "bc_adroit.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    return tmp / "run", recipe.main(cfg)


def test_adroit_recipe_trains_and_evaluates_on_imported_demos(adroit_run):
    run_dir, summary = adroit_run
    run = RunDir(run_dir)
    assert json.loads(run.summary.read_text()) == summary
    assert summary["task"] == "door" and summary["camera"] == "vil_camera"
    assert summary["steps"] == 3 and summary["eval_episodes"] == 2
    assert 0.0 <= summary["last_success_rate"] <= summary["best_success_rate"] <= 1.0
    payload = load_checkpoint(run.last)
    env = payload["config"]["env"]
    assert env["suite"] == "adroit" and env["crop_low"] == [-0.5, -0.45, 0.005]  # door's box
    assert len(env["robot_state_indices"]) == 27
    opt = payload["config"]["optim"]
    assert (opt["schedule"], opt["warmup_fraction"], opt["epochs"]) == ("cosine", 0.1, 1)
    # the head maps embedding + 27-D robot state to the 28-D door action
    weights = [v for k, v in payload["model"].items() if k.endswith("weight") and v.dim() == 2]
    assert weights[-1].shape[0] == 28


def test_paper_adroit_preset_is_the_papers_protocol():
    register_configs()
    with initialize_config_dir(str(ROOT / "recipes" / "conf"), version_base="1.3"):
        cfg = as_bc_config(compose("adroit", overrides=["env.task=pen"]))
    assert (cfg.env.suite, cfg.env.camera, cfg.env.image_size, cfg.env.num_points) == (
        "adroit", "vil_camera", 224, 1024)
    assert cfg.env.max_episode_steps == 100  # pen's horizon, resolved from envs/adroit.yaml
    assert (cfg.optim.schedule, cfg.optim.warmup_fraction, cfg.optim.lr) == ("cosine", 0.1, 1e-3)
    assert (cfg.optim.epochs, cfg.eval.every_epochs, cfg.eval.episodes) == (100, 10, 25)
    assert (cfg.data.train_episodes, cfg.policy.encoder.backbone) == (100, "clip_vit_b32")
    assert (cfg.policy.head.name, cfg.policy.encoder.class_token) == ("bn_mlp", "new")
    assert cfg.policy.encoder.lora.targets == "qkv_separate" and cfg.policy.encoder.lora.rslora


class Zero(nn.Module):
    def forward(self, robot_state: torch.Tensor) -> torch.Tensor:
        return torch.zeros(*robot_state.shape[:-1], 28)


def _door_open_on_even_seeds(cfg, *, seed=None, episode_seeds=None):
    """``make_env``, but layouts with an even seed start with the door open (success)."""
    env = make_env(cfg, seed=seed, episode_seeds=episode_seeds)
    raw, wrapper = unwrap_adroit(env), task_gym(env)
    reset_model = raw.reset_model

    def open_on_even():
        obs = reset_model()
        if wrapper.layout_seed is not None and wrapper.layout_seed % 2 == 0:
            qpos = raw.data.qpos.copy()
            qpos[raw.door_hinge_addrs] = 1.5
            raw.set_state(qpos, raw.data.qvel.copy())
        return obs

    raw.reset_model = open_on_even
    return env


def test_collector_evaluation_counts_each_seed_once_on_the_task_horizon():
    env_cfg = _adroit("door", image_size=32, num_points=32)
    cfg = EvalConfig(episodes=3, seed_start=10, num_envs=1, stop_on_success=True)
    policy = TensorDictModule(Zero(), [keys.ROBOT_STATE], [keys.ACTION])
    out = evaluate(policy, env_cfg, cfg, env_factory=_door_open_on_even_seeds)
    episodes = {e["seed"]: e for e in out["episodes"]}
    assert sorted(episodes) == [10, 11, 12] and out[M.EVAL_NUM_EPISODES] == 3
    assert out[M.EVAL_SUCCESS_RATE] == pytest.approx(2 / 3)
    assert [episodes[s]["success"] for s in (10, 11, 12)] == [True, False, True]
    # door's horizon is 200 steps (envs/adroit.yaml); the success ends the episode
    assert episodes[11]["length"] == 200
    assert episodes[10]["length"] == episodes[12]["length"] == 1


@pytest.mark.parametrize("terminate", [True, False])
def test_terminate_on_success_and_episode_seeds_are_wired_for_adroit(terminate):
    cfg = _adroit("door", image_size=32, num_points=32, terminate_on_success=terminate)
    env = _door_open_on_even_seeds(cfg, episode_seeds=[4, 5])
    try:
        td = env.reset()
        assert task_gym(env).layout_seed == 4
        nxt = env.step(td.set(keys.ACTION, torch.zeros(28)))["next"]
        assert nxt[keys.SUCCESS].item() and nxt["terminated"].item() is terminate
        env.reset()
        assert task_gym(env).layout_seed == 5  # the next assigned seed
    finally:
        env.close()


def test_saved_adroit_checkpoint_evaluates_with_the_eval_recipe(adroit_run, tmp_path):
    from lift3d_rl.config import EvalRunConfig
    from lift3d_rl.training.evaluate_checkpoint import evaluate_checkpoint

    run_dir, summary = adroit_run
    cfg = EvalRunConfig(checkpoint=str(RunDir(run_dir).best), output=str(tmp_path / "e.json"))
    cfg.eval.episodes = 2
    result = evaluate_checkpoint(cfg)  # the env and the 28-D policy rebuilt from the config
    assert result[M.EVAL_NUM_EPISODES] == 2
    assert result[M.EVAL_SUCCESS_RATE] == summary["best_success_rate"]  # same seeds, weights
    assert all(e["length"] == 15 for e in result["episodes"])  # the run's horizon
