"""Collection logic (seeds, success filter, retries, atomic writes) on a simulator-free env.

``ReachToyEnv`` follows the lift3d_rl key contract (39-D ``observation``, ``robot_state``,
``point_cloud``, ``num_valid_points``, ``success``, ``step_count``) with a seeded goal,
so the collection code runs in milliseconds. MetaWorld end-to-end tests live in
``test_data_metaworld.py``.
"""

from __future__ import annotations

import dataclasses
import filecmp
import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, StepCounter, TransformedEnv

from lift3d_rl import keys
from lift3d_rl.config import DataConfig, EnvConfig
from lift3d_rl.data import (
    DatasetCorruptedError,
    DatasetError,
    DatasetMismatchError,
    DatasetNotFoundError,
    collect_demos,
    collect_episode,
    collect_split,
    dataset_dir,
    ensure_demos,
    load_demos,
    load_split,
    read_metadata,
    storage,
)

N_POINTS = 32
T = 12
UNREACHABLE_EVERY = 3  # seeds with seed % 3 == 1 put the goal out of reach


class ReachToyEnv(EnvBase):
    """A point that moves by ``0.05 * action[:3]`` towards a seeded goal.

    Seeds ``s`` with ``s % 3 == 1`` place the goal 10 m away, so no expert succeeds.
    """

    def __init__(self) -> None:
        super().__init__(batch_size=torch.Size([]))
        self.observation_spec = Composite(
            {
                keys.PRIVILEGED_STATE: Unbounded((39,), dtype=torch.float32),
                keys.ROBOT_STATE: Unbounded((4,), dtype=torch.float32),
                keys.POINT_CLOUD: Unbounded((N_POINTS, 3), dtype=torch.float32),
                keys.NUM_VALID_POINTS: Unbounded((1,), dtype=torch.int64),
                keys.SUCCESS: Categorical(2, shape=(1,), dtype=torch.bool),
            }
        )
        self.action_spec = Bounded(-1.0, 1.0, (4,), dtype=torch.float32)
        self.reward_spec = Unbounded((1,), dtype=torch.float32)
        self._rng = np.random.default_rng(0)
        self._pos = np.zeros(3)
        self._goal = np.zeros(3)
        self._cloud = np.zeros((N_POINTS, 3))

    def _obs(self) -> TensorDict:
        obs = np.zeros(39, dtype=np.float32)
        obs[:3], obs[3], obs[36:] = self._pos, 1.0, self._goal
        success = np.linalg.norm(self._pos - self._goal) < 0.05
        cloud = self._cloud + self._pos  # moves with the "robot"
        return TensorDict(
            {
                keys.PRIVILEGED_STATE: torch.from_numpy(obs),
                keys.ROBOT_STATE: torch.from_numpy(obs[:4].copy()),
                keys.POINT_CLOUD: torch.from_numpy(cloud.astype(np.float32)),
                keys.NUM_VALID_POINTS: torch.tensor([N_POINTS]),
                keys.SUCCESS: torch.tensor([bool(success)]),
                "reward": torch.tensor([-float(np.linalg.norm(self._pos - self._goal))]),
                "done": torch.tensor([False]),
                "terminated": torch.tensor([False]),
            },
            batch_size=[],
        )

    def _reset(self, tensordict=None, seed: int | None = None, **kwargs):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._pos = self._rng.uniform(-0.1, 0.1, 3)
        far = seed is not None and seed % UNREACHABLE_EVERY == 1
        self._goal = self._rng.uniform(-0.2, 0.2, 3) + (10.0 if far else 0.0)
        self._cloud = self._rng.normal(0.0, 0.05, (N_POINTS, 3))
        return self._obs().exclude("reward")

    def _step(self, tensordict):
        self._pos = self._pos + 0.05 * tensordict[keys.ACTION][:3].numpy().astype(np.float64)
        return self._obs()

    def _set_seed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)


class GoalExpert(nn.Module):
    """Proportional controller to the goal in ``observation[36:39]``, clipped to [-1, 1]."""

    def __init__(self, gain: float = 10.0) -> None:
        super().__init__()
        self.gain = gain

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        xyz = (self.gain * (obs[..., 36:39] - obs[..., :3])).clamp(-1, 1)
        return torch.cat([xyz, torch.zeros_like(xyz[..., :1])], -1)


def make_toy_env() -> TransformedEnv:
    return TransformedEnv(ReachToyEnv(), StepCounter(max_steps=T))


def goal_expert(gain: float = 10.0) -> TensorDictModule:
    return TensorDictModule(GoalExpert(gain), in_keys=[keys.PRIVILEGED_STATE],
                            out_keys=[keys.ACTION])


def configs(tmp_path: Path, **data_kw) -> tuple[EnvConfig, DataConfig]:
    env_cfg = EnvConfig(
        task="toy-reach", camera="corner", num_points=N_POINTS, image_size=64, max_episode_steps=T
    )
    data_kw = {"train_episodes": 3, "val_episodes": 2, "max_retries": 5, **data_kw}
    data_cfg = DataConfig(root=str(tmp_path / "demos"), **data_kw)
    return env_cfg, data_cfg


def collect(env_cfg, data_cfg, **kw) -> Path:
    return collect_demos(
        env_cfg,
        data_cfg,
        env=make_toy_env(),
        expert=kw.pop("expert", None) or goal_expert(),
        progress=False,
        **kw,
    )


def test_success_filter_skips_failing_seeds(tmp_path):
    env_cfg, data_cfg = configs(tmp_path, train_episodes=4, val_episodes=2)
    path = collect(env_cfg, data_cfg)
    meta = read_metadata(path)
    train, val = meta["splits"]["train"], meta["splits"]["val"]
    # seeds 1 and 4 are unreachable -> rejected, next unused seeds taken instead
    assert train["seeds"] == [0, 2, 3, 5]
    assert train["rejected_seeds"] == [1, 4]
    assert val["seeds"] == [10_001, 10_002] and val["rejected_seeds"] == [10_000]  # 10000 % 3 == 1
    assert all(n >= data_cfg.min_success_steps for n in train["success_steps"])
    td = load_split(env_cfg, data_cfg, "train")
    assert td.shape == (4 * T,)
    per_ep = td.get(("next", keys.SUCCESS)).reshape(4, T).sum(-1)
    assert per_ep.tolist() == train["success_steps"]
    assert td.get(keys.SEED).reshape(4, T)[:, 0].tolist() == train["seeds"]


def test_split_seeds_are_disjoint_and_recorded(tmp_path):
    env_cfg, data_cfg = configs(tmp_path)
    collect(env_cfg, data_cfg)
    train, val = load_split(env_cfg, data_cfg, "train"), load_split(env_cfg, data_cfg, "val")
    train_seeds, val_seeds = (
        set(train[keys.SEED].unique().tolist()),
        set(val[keys.SEED].unique().tolist()),
    )
    assert train_seeds and val_seeds and not train_seeds & val_seeds
    assert min(val_seeds) >= data_cfg.val_seed_start
    meta = read_metadata(dataset_dir(env_cfg, data_cfg))
    assert sorted(train_seeds) == meta["splits"]["train"]["seeds"]


def test_overlapping_seed_ranges_rejected(tmp_path):
    env_cfg, data_cfg = configs(tmp_path, train_episodes=10, val_seed_start=5)
    with pytest.raises(ValueError, match="overlap"):
        collect(env_cfg, data_cfg)


def test_retry_bound_raises_naming_task(tmp_path):
    env_cfg, data_cfg = configs(tmp_path, max_retries=2)
    lazy = goal_expert(gain=0.0)  # never moves -> never succeeds
    with pytest.raises(DatasetError, match="toy-reach/corner train.*max_retries=2"):
        collect(env_cfg, data_cfg, expert=lazy)
    assert not dataset_dir(env_cfg, data_cfg).exists()


def test_collect_split_counts_rejections_exactly():
    env = make_toy_env()
    with pytest.raises(DatasetError, match="3 episodes"):
        collect_split(
            env,
            goal_expert(0.0),
            num_episodes=1,
            seed_start=0,
            max_steps=T,
            min_success_steps=1,
            max_retries=2,
            progress=False,
        )
    res = collect_split(
        env,
        goal_expert(0.0),
        num_episodes=2,
        seed_start=0,
        max_steps=T,
        min_success_steps=0,
        max_retries=0,
        progress=False,
    )
    assert res.seeds == [0, 1] and res.rejected_seeds == []


def test_same_config_is_byte_identical(tmp_path):
    env_cfg, data_cfg = configs(tmp_path / "a")
    a = collect(env_cfg, data_cfg)
    b = collect(env_cfg, dataclasses.replace(data_cfg, root=str(tmp_path / "b" / "demos")))
    cmp = filecmp.dircmp(a, b)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) > 5
    for rel in files:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    assert not cmp.left_only and not cmp.right_only


def test_stored_keys_match_env(tmp_path):
    env_cfg, data_cfg = configs(tmp_path)
    collect(env_cfg, data_cfg)
    rb = load_demos(env_cfg, data_cfg, batch_size=5, seed=0)
    batch = rb.sample()
    reset = make_toy_env().reset(seed=0)
    for key in reset.keys(True, True):
        assert key in batch.keys(True, True), key
        assert batch.get(key).shape[1:] == reset.get(key).shape, key
        assert batch.get(key).dtype == reset.get(key).dtype, key
    assert batch[keys.ACTION].shape == (5, 4) and batch[keys.ACTION].abs().max() <= 1
    for k in ("reward", "done", "terminated", "truncated", keys.SUCCESS):
        assert ("next", k) in batch.keys(True, True)
    # next-observation copies are not stored
    assert ("next", keys.POINT_CLOUD) not in batch.keys(True, True)
    assert batch[keys.EPISODE].dtype == batch[keys.STEP].dtype == torch.int64


def test_replay_buffer_seeded_epochs(tmp_path):
    env_cfg, data_cfg = configs(tmp_path)
    collect(env_cfg, data_cfg)

    def epoch(seed):
        rb = load_demos(env_cfg, data_cfg, batch_size=7, seed=seed)
        return torch.cat([b[keys.STEP].squeeze(-1) * 100 + b[keys.EPISODE].squeeze(-1) for b in rb])

    e0, e0b, e1 = epoch(0), epoch(0), epoch(1)
    assert torch.equal(e0, e0b) and not torch.equal(e0, e1)
    assert e0.numel() == 3 * T and e0.unique().numel() == 3 * T  # one epoch, no repeats


def test_rerun_skips_complete_dataset(tmp_path, monkeypatch):
    env_cfg, data_cfg = configs(tmp_path)
    path = collect(env_cfg, data_cfg)
    mtime = (path / storage.METADATA_FILE).stat().st_mtime_ns

    def boom(*a, **k):
        raise AssertionError("collection should have been skipped")

    monkeypatch.setattr("lift3d_rl.data.demos.collect.collect_split", boom)
    assert collect(env_cfg, data_cfg) == path
    assert ensure_demos(env_cfg, data_cfg) == path
    assert (path / storage.METADATA_FILE).stat().st_mtime_ns == mtime


def test_interrupted_write_leaves_nothing_that_loads(tmp_path, monkeypatch):
    env_cfg, data_cfg = configs(tmp_path)

    def crash(*a, **k):
        raise KeyboardInterrupt("simulated crash after the splits were written")

    monkeypatch.setattr(storage, "_hash_files", crash)
    with pytest.raises(KeyboardInterrupt):
        collect(env_cfg, data_cfg)
    root = Path(data_cfg.root)
    assert list(root.iterdir()) == []  # temp dir removed, nothing renamed into place
    with pytest.raises(DatasetNotFoundError, match="collect_metaworld.py env.task=toy-reach"):
        load_split(env_cfg, data_cfg)


def test_killed_write_leftover_is_ignored_and_cleaned(tmp_path):
    env_cfg, data_cfg = configs(tmp_path)
    path = dataset_dir(env_cfg, data_cfg)
    stale = path.parent / f".{path.name}.tmp-999999999-deadbeef"  # no such pid
    (stale / "train").mkdir(parents=True)
    with pytest.raises(DatasetNotFoundError):
        load_split(env_cfg, data_cfg)
    collect(env_cfg, data_cfg)
    assert not stale.exists() and load_split(env_cfg, data_cfg).shape == (3 * T,)


def test_errors_missing_incomplete_corrupted_mismatch(tmp_path):
    env_cfg, data_cfg = configs(tmp_path)
    with pytest.raises(DatasetNotFoundError, match="python recipes/collect_metaworld.py"):
        load_demos(env_cfg, data_cfg, batch_size=4)
    no_collect = dataclasses.replace(data_cfg, collect_if_missing=False)
    with pytest.raises(DatasetNotFoundError, match="env.camera=corner"):
        ensure_demos(env_cfg, no_collect)

    path = collect(env_cfg, data_cfg)
    meta_file = path / storage.METADATA_FILE
    meta = json.loads(meta_file.read_text())

    with pytest.raises(DatasetMismatchError, match=r"env.crop_low.*data.train_episodes"):
        load_split(
            dataclasses.replace(env_cfg, crop_low=[-0.5, 0.3, 0.0]),
            dataclasses.replace(data_cfg, train_episodes=4),
        )
    with pytest.raises(DatasetMismatchError, match="overwrite=true"):
        collect(env_cfg, dataclasses.replace(data_cfg, val_episodes=1))
    with pytest.raises(ValueError, match="expected one of"):
        load_split(env_cfg, data_cfg, "test")

    # a flipped byte in a tensor file fails the checksum
    victim = path / "train" / f"{keys.POINT_CLOUD}.memmap"
    raw = bytearray(victim.read_bytes())
    raw[0] ^= 0xFF
    victim.write_bytes(bytes(raw))
    with pytest.raises(DatasetCorruptedError, match="checksums"):
        load_split(env_cfg, data_cfg)

    meta_file.write_text(json.dumps({**meta, "complete": False}))
    with pytest.raises(DatasetCorruptedError,
                       match="not marked complete.*make it again with: python recipes/collect"):
        load_split(env_cfg, data_cfg)
    meta_file.write_text("{truncated")
    with pytest.raises(DatasetCorruptedError, match="unreadable"):
        load_split(env_cfg, data_cfg)
    meta_file.unlink()
    with pytest.raises(DatasetCorruptedError, match="incomplete"):
        load_split(env_cfg, data_cfg)
    # ensure_demos recollects an incomplete dataset when allowed
    assert (
        collect_demos(env_cfg, data_cfg, env=make_toy_env(), expert=goal_expert(), progress=False)
        == path
    )
    assert load_split(env_cfg, data_cfg).shape == (3 * T,)


def test_no_pickles_on_disk(tmp_path):
    env_cfg, data_cfg = configs(tmp_path)
    path = collect(env_cfg, data_cfg)
    suffixes = {p.suffix for p in path.rglob("*") if p.is_file()}
    assert suffixes <= {".memmap", ".json"}, suffixes


def test_store_depth_needs_env_depth():
    with pytest.raises(DatasetError, match="data.store_depth=true but the env does not emit"):
        collect_episode(make_toy_env(), goal_expert(), 0, max_steps=3, store_depth=True)
    with pytest.raises(ValueError, match="unbatched env"):
        from torchrl.envs import SerialEnv

        collect_episode(SerialEnv(1, make_toy_env), goal_expert(), 0, max_steps=3)


def test_demos_of_a_stale_reset_task_from_before_the_fix_are_flagged(tmp_path, caplog):
    """drawer-open demos without the position-update mark: reused, with a warning that
    says how to collect them again; with the mark (what collection writes now), silent."""
    env_cfg, data_cfg = configs(tmp_path)
    env_cfg = dataclasses.replace(env_cfg, task="drawer-open")
    path = collect(env_cfg, data_cfg)
    meta_file = path / storage.METADATA_FILE
    meta = json.loads(meta_file.read_text())
    assert meta["metaworld_reset_positions"] == "updated"
    with caplog.at_level(logging.WARNING, logger="lift3d_rl.data.demos.collect"):
        assert collect(env_cfg, data_cfg) == path
    assert "recomputed MetaWorld's positions" not in caplog.text
    del meta["metaworld_reset_positions"]
    meta_file.write_text(json.dumps(meta))
    with caplog.at_level(logging.WARNING, logger="lift3d_rl.data.demos.collect"):
        assert collect(env_cfg, data_cfg) == path  # reused, not recollected behind one's back
    assert "recomputed MetaWorld's positions" in caplog.text
    assert "overwrite=true" in caplog.text
