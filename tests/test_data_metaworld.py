"""End-to-end demos through the real MetaWorld env stack (``lift3d_rl.envs.make_env``)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.config import DataConfig, EnvConfig
from lift3d_rl.data import (
    DatasetError,
    ScriptedExpert,
    collect_demos,
    dataset_dir,
    load_demos,
    load_split,
    make_expert,
    read_metadata,
)
from lift3d_rl.envs import resolve_env_config

pytestmark = pytest.mark.mujoco

STEPS = 60  # reach-v3's expert first succeeds around step 35-45


@pytest.fixture(scope="module")
def cfgs(tmp_path_factory):
    env_cfg = EnvConfig(
        task="reach", camera="corner", image_size=128, num_points=256, max_episode_steps=STEPS
    )
    root = tmp_path_factory.mktemp("mw") / "demos"
    data_cfg = DataConfig(root=str(root), train_episodes=2, val_episodes=1, max_retries=3)
    collect_demos(env_cfg, data_cfg, progress=False)
    return env_cfg, data_cfg


@pytest.fixture(scope="module")
def env(cfgs):
    from lift3d_rl.envs import make_env

    e = make_env(cfgs[0])
    yield e
    e.close()


def test_expert_clips_to_executed_action():
    import gymnasium as gym
    import metaworld  # noqa: F401

    gym_env = gym.make("Meta-World/MT1", env_name="button-press-v3")
    obs, _ = gym_env.reset(seed=0)
    gym_env.close()
    obs_t = torch.from_numpy(obs.astype(np.float32))
    raw = ScriptedExpert("button-press", clip=None)(obs_t)
    assert raw.abs().max() > 1  # the scripted gains exceed the bounds here
    obs_td = TensorDict({keys.PRIVILEGED_STATE: torch.stack([obs_t, obs_t])}, batch_size=[2])
    td = make_expert("button-press")(obs_td)
    assert td[keys.ACTION].shape == (2, 4) and td[keys.ACTION].dtype == torch.float32
    torch.testing.assert_close(td[keys.ACTION][0], raw.clamp(-1, 1))
    with pytest.raises(ValueError, match="expected one of"):
        make_expert("no-such-task")
    with pytest.raises(ValueError, match="39-D"):
        ScriptedExpert("reach")(torch.zeros(3, 7))


def test_keys_and_shapes_equal_the_env(cfgs, env):
    env_cfg, data_cfg = cfgs
    batch = load_demos(env_cfg, data_cfg, batch_size=8, seed=0).sample()
    reset = env.reset(seed=0)
    for key in reset.keys(True, True):
        if key in (keys.DEPTH, keys.PIXELS):
            continue
        assert batch.get(key).shape[1:] == reset.get(key).shape, key
        assert batch.get(key).dtype == reset.get(key).dtype, key
    assert batch[keys.POINT_CLOUD].shape == (8, env_cfg.num_points, 3)
    assert batch[keys.ACTION].shape == (8, 4) and batch[keys.ACTION].abs().max() <= 1
    assert ("next", keys.POINT_CLOUD) not in batch.keys(True, True)
    # a sampled batch feeds what the env's action spec expects
    assert env.action_spec.is_in(batch[keys.ACTION][0])


def test_episodes_replay_from_recorded_seed(cfgs, env):
    env_cfg, data_cfg = cfgs
    td = load_split(env_cfg, data_cfg, "train")
    meta = read_metadata(dataset_dir(env_cfg, data_cfg))
    assert meta["splits"]["train"]["steps"] == td.shape[0] == 2 * STEPS
    ep1 = td[td[keys.EPISODE].squeeze(-1) == 1]
    seed = int(ep1[keys.SEED][0])
    reset = env.reset(seed=seed)
    torch.testing.assert_close(reset[keys.PRIVILEGED_STATE], ep1[keys.PRIVILEGED_STATE][0])
    torch.testing.assert_close(reset[keys.POINT_CLOUD], ep1[keys.POINT_CLOUD][0])
    # the stored action is the clipped expert action on the stored observation
    expert = ScriptedExpert(env_cfg.task, clip=None)
    torch.testing.assert_close(ep1[keys.ACTION], expert(ep1[keys.PRIVILEGED_STATE]).clamp(-1, 1))
    assert ep1[keys.STEP].squeeze(-1).tolist() == list(range(STEPS))
    assert bool(ep1["next", "truncated"][-1]) and not ep1["next", "done"][:-1].any()
    assert int(ep1["next", keys.SUCCESS].sum()) >= data_cfg.min_success_steps


def test_splits_disjoint_and_metadata(cfgs):
    env_cfg, data_cfg = cfgs
    meta = read_metadata(dataset_dir(env_cfg, data_cfg))
    train, val = meta["splits"]["train"]["seeds"], meta["splits"]["val"]["seeds"]
    assert len(train) == 2 and len(val) == 1 and not set(train) & set(val)
    assert meta["task"] == "reach" and meta["camera"] == "corner"
    assert meta["num_points"] == 256 and meta["image_size"] == 128
    assert meta["env"]["crop_low"] == resolve_env_config(env_cfg).crop_low  # the suite's box
    assert meta["suite"] == "metaworld" and meta["env"]["suite"] == "metaworld"
    assert meta["specs"] == {"action": {"shape": [4], "low": -1.0, "high": 1.0},
                             "robot_state": {"shape": [4]}}
    assert "clipped" in meta["action"] and meta["versions"]["lift3d_rl"]
    assert any("FarthestPointSample(num_points=256" in t for t in meta["transforms"])


def test_same_config_byte_identical(cfgs, tmp_path):
    env_cfg, data_cfg = cfgs
    again = dataclasses.replace(data_cfg, root=str(tmp_path / "demos"))
    b = collect_demos(env_cfg, again, progress=False)
    a = dataset_dir(env_cfg, data_cfg)
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b
    for rel in files_a:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


def test_optional_depth_and_pixels(tmp_path):
    env_cfg = EnvConfig(task="reach", image_size=64, num_points=128, max_episode_steps=8)
    data_cfg = DataConfig(
        root=str(tmp_path), train_episodes=1, val_episodes=0, min_success_steps=0,
        store_depth=True, store_pixels=True,
    )  # fmt: skip
    collect_demos(env_cfg, data_cfg, progress=False)
    td = load_split(env_cfg, data_cfg)
    assert td[keys.DEPTH].shape == (8, 64, 64) and td[keys.DEPTH].dtype == torch.float32
    assert td[keys.PIXELS].shape == (8, 64, 64, 3) and td[keys.PIXELS].dtype == torch.uint8
    assert (td[keys.DEPTH] > 0).all() and td[keys.PIXELS].float().std() > 0
    with pytest.raises(Exception, match="no 'val' episodes"):
        load_split(env_cfg, data_cfg, "val")
    plain = dataclasses.replace(data_cfg, store_depth=False, store_pixels=False)
    with pytest.raises(Exception, match="data.store_depth"):
        load_split(env_cfg, plain)


def test_real_env_rejection_names_task(tmp_path):
    env_cfg = EnvConfig(task="button-press", image_size=64, num_points=128, max_episode_steps=6)
    data_cfg = DataConfig(root=str(tmp_path), train_episodes=1, val_episodes=0, max_retries=1)
    with pytest.raises(DatasetError, match="button-press/corner train.*max_retries=1"):
        collect_demos(env_cfg, data_cfg, progress=False)  # 6 steps: the expert cannot succeed
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_recipe_command_line(tmp_path):
    recipe = Path(__file__).resolve().parents[1] / "recipes" / "collect_metaworld.py"
    args = [
        "env.task=reach", "env.image_size=64", "env.num_points=128",
        "env.max_episode_steps=50", "data.root=demos", "data.train_episodes=1",
        "data.val_episodes=1", "cameras=[corner,corner2]", "progress=false",
    ]  # fmt: skip
    run = subprocess.run(
        [sys.executable, str(recipe), *args], cwd=tmp_path, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    for camera in ("corner", "corner2"):
        path = tmp_path / "demos" / f"reach_{camera}_128pts_64px"
        meta = read_metadata(path)
        assert meta["splits"]["train"]["steps"] == 50 and meta["camera"] == camera
        assert str(path) in run.stdout
    mtime = (path / "metadata.json").stat().st_mtime_ns
    rerun = subprocess.run(
        [sys.executable, str(recipe), *args], cwd=tmp_path, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert (path / "metadata.json").stat().st_mtime_ns == mtime  # complete dataset skipped


@pytest.mark.slow
def test_paper_default_dataset(tmp_path):
    """25 + 5 episodes x 200 steps, 224 px, 1024 points: about 2 min on 2 cores."""
    env_cfg, data_cfg = EnvConfig(task="button-press"), DataConfig(root=str(tmp_path))
    collect_demos(env_cfg, data_cfg, progress=False)
    meta = read_metadata(dataset_dir(env_cfg, data_cfg))
    assert meta["splits"]["train"]["steps"] == 5000 and meta["splits"]["val"]["steps"] == 1000
    assert meta["splits"]["train"]["seeds"][0] == 0 and meta["splits"]["val"]["seeds"][0] == 10_000
    rb = load_demos(env_cfg, data_cfg, batch_size=16, seed=0)
    assert len(rb) == 5000 and rb.sample()[keys.POINT_CLOUD].shape == (16, 1024, 3)
