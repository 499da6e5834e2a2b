"""Pitfalls a user's own code would hit, and what the library does about each.

* The simulator's full state is privileged: stored and emitted under a name no policy
  reads by accident, and old datasets (which called it ``observation``) are refused.
* A policy writes ``action`` into a demonstration batch: the naive loss is 0, the
  documented ones (``make_loss``, ``batch.exclude("action")``) are not.
"""

from __future__ import annotations

import json

import pytest
import torch
from tensordict.nn import TensorDictModule
from test_data_storage import make_demo_td

from lift3d_rl import keys
from lift3d_rl.data import storage


@pytest.mark.mujoco
def test_env_emits_no_observation_key_and_a_default_module_fails():
    from lift3d_rl.config import EnvConfig
    from lift3d_rl.envs import make_env

    env = make_env(EnvConfig(task="reach", image_size=64, num_points=64,
                             max_episode_steps=3), seed=0)
    try:
        assert "observation" not in env.observation_spec.keys(True)
        assert env.observation_spec[keys.PRIVILEGED_STATE].shape == (39,)
        td = env.reset()
        torch.testing.assert_close(td[keys.ROBOT_STATE], td[keys.PRIVILEGED_STATE][:4])
        cheat = TensorDictModule(torch.nn.Linear(39, 4), in_keys=["observation"],
                                 out_keys=["action"])
        with pytest.raises(KeyError, match="observation"):
            cheat(td)
    finally:
        env.close()


def test_dataset_of_the_old_key_layout_is_refused_with_the_recollect_command(tmp_path):
    path = storage.write_dataset(tmp_path / "ds", {"train": make_demo_td(1, 3)}, {})
    meta = json.loads((path / storage.METADATA_FILE).read_text())
    meta["format_version"] = 1
    (path / storage.METADATA_FILE).write_text(json.dumps(meta))
    cmd = "python recipes/collect_metaworld.py task=reach"
    with pytest.raises(storage.DatasetCorruptedError,
                       match=r"format version 1.*'privileged_state' \(was 'observation'\).*"
                             r"collect_metaworld\.py task=reach"):
        storage.read_metadata(path, command=cmd)


def test_naive_loss_on_a_demo_batch_is_zero_and_make_loss_is_not():
    from tensordict import TensorDict
    from tensordict.nn import TensorDictSequential

    from lift3d_rl.training import make_loss

    torch.manual_seed(0)
    policy = TensorDictSequential(TensorDictModule(
        torch.nn.Linear(4, 4), in_keys=[keys.ROBOT_STATE], out_keys=[keys.ACTION]))
    batch = TensorDict({keys.ROBOT_STATE: torch.randn(8, 4),
                        keys.ACTION: torch.rand(8, 4) * 2 - 1}, batch_size=[8])
    bc = make_loss(policy)(batch.clone())["loss_bc"]
    kept = torch.nn.functional.mse_loss(policy(batch.exclude(keys.ACTION))[keys.ACTION],
                                        batch[keys.ACTION])
    torch.testing.assert_close(bc, kept)
    assert bc.item() > 0.01
    naive = torch.nn.functional.mse_loss(policy(batch)[keys.ACTION], batch[keys.ACTION])
    assert naive.item() == 0.0  # the pitfall the docstrings and the docs warn about
