"""``lerobot-eval --env.type=lift3d_metaworld`` vs our own evaluation of the same run.

A tiny MetaWorld BC run (``sim_setup.py``: our ``lift3d_rl.training.train``, 1 demo, 3
steps) is converted to LeRobot's ``pretrained_model/`` (``convert to-lerobot``), then
evaluated on the same seeds by our collector evaluation (``evaluate_checkpoint``, as
``recipes/eval_metaworld.py``) and by ``lerobot-eval`` (one env, and three in its async
vector env): per episode the success and the return agree (returns to 1e-4: ours sums
float32 rewards, LeRobot float64 ones).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from plugin_env import LEROBOT_07, plugin_env  # noqa: E402
from sim_setup import ENV, EVAL_SEED_START  # noqa: E402

N_EPISODES = 3
SETUP = Path(__file__).resolve().parent / "sim_setup.py"
ENV_ARGS = [f"--env.task={ENV['task']}", f"--env.image_size={ENV['image_size']}",
            f"--env.num_points={ENV['num_points']}",
            f"--env.max_episode_steps={ENV['max_episode_steps']}"]


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory) -> tuple[Path, Path, Path]:
    """(our checkpoint, its LeRobot pretrained_model/, the tmp dir)."""
    tmp = tmp_path_factory.mktemp("sim")
    env = plugin_env(tmp)
    run = subprocess.run([sys.executable, str(SETUP), str(tmp)], env=env, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, (run.stdout + run.stderr)[-4000:]
    ckpt = tmp / "run" / "checkpoints" / "last.pt"
    out = tmp / "pretrained_model"
    conv = subprocess.run([sys.executable, "-m", "lerobot_policy_lift3d.convert", "to-lerobot",
                           str(ckpt), str(out)], env=env, capture_output=True, text=True,
                          timeout=600)
    assert conv.returncode == 0, (conv.stdout + conv.stderr)[-4000:]
    return ckpt, out, tmp


def test_env_config_is_registered_with_lerobots_features():
    import lerobot_policy_lift3d  # noqa: F401
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.utils import env_to_policy_features

    cfg = EnvConfig.get_choice_class("lift3d_metaworld")(num_points=128)
    feats = env_to_policy_features(cfg)
    assert feats["observation.pointcloud"].shape == (128, 3)
    assert feats["observation.state"].shape == (4,) and feats["action"].shape == (4,)
    assert cfg.type == "lift3d_metaworld" and cfg.terminate_on_success


def test_env_plays_our_layout_seeds_and_reports_success():
    import torch
    from lerobot.envs.utils import preprocess_observation
    from lerobot_policy_lift3d.env_gym import Lift3DGymEnv

    from lift3d_rl import keys
    from lift3d_rl.config import EnvConfig
    from lift3d_rl.envs.suite import make_env

    fields = {**ENV, "max_episode_steps": 3, "terminate_on_success": True}
    env = Lift3DGymEnv(**fields)
    ours = make_env(EnvConfig(**fields), episode_seeds=[EVAL_SEED_START + 1])
    try:
        assert env._max_episode_steps == 3
        obs, info = env.reset(seed=EVAL_SEED_START + 1)
        td = ours.reset()
        np.testing.assert_array_equal(obs["pointcloud"], td.get(keys.POINT_CLOUD).numpy())
        np.testing.assert_array_equal(obs["agent_pos"], td.get(keys.ROBOT_STATE).numpy())
        assert info["is_success"] is False and env.layout_seed == EVAL_SEED_START + 1
        lo = preprocess_observation({k: v[None] for k, v in obs.items()})
        assert set(lo) == {"observation.pointcloud", "observation.state"}
        action = np.array([0.1, -0.2, 0.3, 0.5], np.float32)
        for _ in range(3):
            obs, reward, terminated, truncated, info = env.step(action)
            td.set("action", torch.as_tensor(action))
            nxt = ours.step(td).get("next")
            assert reward == pytest.approx(float(nxt.get("reward")), abs=1e-6)
            assert info["is_success"] == bool(nxt.get(keys.SUCCESS))
            np.testing.assert_array_equal(obs["pointcloud"], nxt.get(keys.POINT_CLOUD).numpy())
            td = nxt.exclude("reward", "done", "terminated", "truncated")
        assert truncated and not terminated  # the horizon
    finally:
        env.close()
        ours.close()


@pytest.mark.skipif(LEROBOT_07, reason=(
    "LeRobot 0.7's make_env builds envs from EnvConfig.sim_settings() and refuses a "
    "create_envs override (lerobot/envs/factory.py:111): lift3d_metaworld is 0.6.1's API "
    "until ported (README.md, 'Tested with')"))
def test_lerobot_eval_matches_our_evaluation(sim_run):
    from lift3d_rl.config import EvalConfig
    from lift3d_rl.config.checkpoint_eval import EvalRunConfig
    from lift3d_rl.training.evaluate_checkpoint import evaluate_checkpoint

    ckpt, pretrained, tmp = sim_run
    cfg = json.loads((pretrained / "config.json").read_text())
    assert cfg["type"] == "lift3d" and cfg["calibration"] is None
    assert cfg["input_features"]["observation.pointcloud"]["shape"] == [ENV["num_points"], 3]
    steps = json.loads((pretrained / "policy_preprocessor.json").read_text())["steps"]
    assert not any("lift3d_depth_to_cloud" in json.dumps(s) for s in steps)  # ready clouds
    from lerobot_policy_lift3d.convert import ConversionError, from_lerobot

    with pytest.raises(ConversionError, match="ready clouds"):
        from_lerobot(pretrained, tmp / "back.pt")  # the run itself is ours

    ours = evaluate_checkpoint(EvalRunConfig(
        checkpoint=str(ckpt), output=str(tmp / "ours.json"),
        eval=EvalConfig(episodes=N_EPISODES, seed_start=EVAL_SEED_START, videos=0,
                        persistent_workers=False)))["episodes"]
    print("ours", [(e["seed"], e["success"], e["return"]) for e in ours])
    assert [e["seed"] for e in ours] == list(range(EVAL_SEED_START,
                                                   EVAL_SEED_START + N_EPISODES))
    assert len({round(e["return"], 3) for e in ours}) == N_EPISODES  # distinct layouts
    # one env at a time, then all three at once in LeRobot's default async vector env
    for batch in (["--eval.batch_size=1"],
                  [f"--eval.batch_size={N_EPISODES}", "--eval.use_async_envs=true"]):
        out = tmp / f"le_{batch[0].split('=')[1]}"
        run = subprocess.run(
            [sys.executable, "-m", "lerobot.scripts.lerobot_eval", f"--policy.path={pretrained}",
             "--env.type=lift3d_metaworld", *ENV_ARGS, f"--eval.n_episodes={N_EPISODES}",
             *batch, f"--seed={EVAL_SEED_START}", f"--output_dir={out}"],
            env=plugin_env(tmp), capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, (run.stdout + run.stderr)[-4000:]
        (task,) = json.loads((out / "eval_info.json").read_text())["per_task"]
        theirs = task["metrics"]
        print("lerobot-eval", batch, list(zip(theirs["successes"], theirs["sum_rewards"],
                                              strict=True)))
        assert [e["success"] for e in ours] == theirs["successes"]
        np.testing.assert_allclose(theirs["sum_rewards"], [e["return"] for e in ours],
                                   rtol=0, atol=1e-4)
