"""The Minari importer on small Adroit datasets made here with minari's own DataCollector.

Everything is offline: the ``minari_root`` fixture (conftest.py) records datasets on our
gymnasium Adroit envs into a temporary ``MINARI_DATASETS_PATH`` (as the D4RL ones were:
``infos["state"]`` from ``get_env_state()`` at every step, or only reset options / seeds),
and the tests import them.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys

import minari
import numpy as np
import pytest
import torch

from lift3d_rl import keys
from lift3d_rl.config import DataConfig, EnvConfig
from lift3d_rl.data import (
    DatasetError,
    DatasetMismatchError,
    DatasetNotFoundError,
    check_dataset,
    collect_command,
    dataset_dir,
    ensure_demos,
    import_minari_demos,
    load_split,
    read_metadata,
)
from lift3d_rl.envs import EnvSpecs, env_specs, make_adroit_env

pytestmark = pytest.mark.mujoco

ENV = EnvConfig(suite="adroit", task="door", image_size=48, num_points=64)


def _data(tmp_path, **kw) -> DataConfig:
    base = dict(root=str(tmp_path / "demos"), train_episodes=2, val_episodes=1,
                min_success_steps=0, episode_steps=10)
    return DataConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def door(minari_root, tmp_path_factory):
    """``D4RL/door/expert-v2`` imported once: 2 train + 1 val episodes of 10 steps."""
    data = _data(tmp_path_factory.mktemp("door"))
    return import_minari_demos(ENV, data, progress=False), data


def _recorded(dataset_id: str, episode: int):
    return next(minari.load_dataset(dataset_id).iterate_episodes([episode]))


def test_state_replay_reproduces_the_recording_and_keeps_its_flags(door):
    path, data = door
    assert path == dataset_dir(ENV, data)
    assert path.relative_to(data.root).as_posix() == "adroit/door_vil_camera_64pts_48px"
    meta = check_dataset(path, ENV, data)  # complete, checksums verified
    replay = meta["replay"]
    assert replay["modes"] == ["state"] and replay["steps_per_episode"] == 10
    assert replay["max_deviation"] < 1e-5 and replay["success_agreement"] == 1.0
    assert meta["splits"]["train"]["seeds"] == [0, 1] and meta["splits"]["val"]["seeds"] == [2]
    assert meta["specs"] == EnvSpecs.from_env(make_adroit_env("door", num_points=8,
                                                              image_size=16)).to_dict()
    assert meta["specs"]["action"]["shape"] == [28]
    assert meta["specs"]["robot_state"]["shape"] == [27]
    assert meta["expert"]["minari_dataset"] == "D4RL/door/expert-v2"

    train = load_split(ENV, data, "train", specs=env_specs(ENV))
    assert train.shape == (20,) and train[keys.POINT_CLOUD].shape == (20, 64, 3)
    assert train[keys.ROBOT_STATE].shape == (20, 27) and train[keys.ACTION].shape == (20, 28)
    for i in (0, 1):
        ep, steps = _recorded("D4RL/door/expert-v2", i), train[i * 10 : (i + 1) * 10]
        np.testing.assert_allclose(steps[keys.PRIVILEGED_STATE].numpy(), ep.observations[:10],
                                   atol=1e-6)
        np.testing.assert_allclose(steps[keys.ACTION].numpy(), ep.actions[:10].clip(-1, 1))
        np.testing.assert_allclose(steps["next", "reward"].numpy()[:, 0], ep.rewards[:10],
                                   rtol=1e-6)
        recorded_success = ep.infos["success"][1:11]
        assert steps["next", keys.SUCCESS][:, 0].tolist() == recorded_success.tolist()
        assert (steps[keys.SEED] == i).all()
    # episode 1 starts with the door open: recorded success on every step, kept as is
    assert train["next", keys.SUCCESS][10:].all() and not train["next", keys.SUCCESS][:10].any()
    assert meta["splits"]["train"]["success_steps"] == [0, 10]


def test_replayed_clouds_are_the_env_rollout_of_the_recorded_actions(door):
    """The stored clouds are what our env renders when it plays the recorded episode."""
    train = load_split(ENV, door[1], "train")
    ep = _recorded("D4RL/door/expert-v2", 0)
    env = make_adroit_env("door", num_points=64, image_size=48)
    td = env.reset(seed=100)
    for t in range(10):
        torch.testing.assert_close(td[keys.POINT_CLOUD], train[t][keys.POINT_CLOUD])
        td = env.step(td.set(keys.ACTION, torch.from_numpy(ep.actions[t])))["next"]
    env.close()


@pytest.mark.parametrize(("source", "mode"), [("test/door/init-v0", "initial_state"),
                                              ("test/door/seed-v0", "seed")])
def test_open_loop_replays_from_the_initial_state_or_the_seed(minari_root, tmp_path, source,
                                                              mode):
    data = _data(tmp_path, source=source, val_episodes=0)
    meta = read_metadata(import_minari_demos(ENV, data, progress=False))
    assert meta["replay"]["modes"] == [mode]
    assert meta["replay"]["max_deviation"] < 1e-5  # same simulator: the replay is exact
    train = load_split(ENV, data, "train")
    ep = _recorded(source, 1)
    np.testing.assert_allclose(train[10:][keys.PRIVILEGED_STATE].numpy(), ep.observations[:10],
                               atol=1e-6)


def test_a_replay_that_does_not_match_the_recording_is_an_error(minari_root, tmp_path):
    with pytest.raises(DatasetError, match=r"episode 0 \(state mode\) deviates .* 0\.05"):
        import_minari_demos(ENV, _data(tmp_path, source="test/door/shifted-v0"), progress=False)
    assert not dataset_dir(ENV, _data(tmp_path)).exists()  # nothing half-written


def test_wrong_task_missing_dataset_and_missing_minari_are_clear_errors(minari_root, tmp_path,
                                                                        monkeypatch):
    with pytest.raises(DatasetMismatchError, match="AdroitHandHammer-v1.*env.task=door"):
        import_minari_demos(ENV, _data(tmp_path, source="test/hammer/random-v0"))
    hammer = dataclasses.replace(ENV, task="hammer")
    with pytest.raises(DatasetNotFoundError, match="minari download D4RL/hammer/expert-v2"):
        import_minari_demos(hammer, _data(tmp_path))
    no_import = dataclasses.replace(_data(tmp_path), collect_if_missing=False)
    with pytest.raises(DatasetNotFoundError, match="recipes/import_adroit.py env.task=hammer"):
        ensure_demos(hammer, no_import)
    assert "minari download D4RL/hammer/expert-v2" in collect_command(hammer, no_import)
    monkeypatch.setitem(sys.modules, "minari", None)
    with pytest.raises(ImportError, match=r"pip install 'lift3d_rl\[adroit\]'"):
        import_minari_demos(ENV, _data(tmp_path / "other"))


def test_spec_mismatch_at_load_time_names_both_sizes(door):
    metaworld_like = EnvSpecs((4,), -1.0, 1.0, (4,))
    with pytest.raises(DatasetMismatchError, match=r"action shape: dataset \[28\], env \[4\]"):
        load_split(ENV, door[1], "train", specs=metaworld_like)


def test_ensure_demos_imports_adroit_through_the_suite_default(minari_root, tmp_path):
    assert os.environ["MINARI_DATASETS_PATH"] == str(minari_root)
    data = _data(tmp_path, train_episodes=1, val_episodes=0)
    path = ensure_demos(ENV, data, progress=False)  # data.source null: D4RL/door/expert-v2
    assert read_metadata(path)["expert"]["minari_dataset"] == "D4RL/door/expert-v2"
    assert ensure_demos(ENV, data, progress=False) == path  # complete: not imported again


def test_import_recipe_imports_each_task_and_prints_the_replay_fidelity(minari_root, tmp_path,
                                                                       capsys):
    import importlib.util
    from pathlib import Path

    from lift3d_rl.config import CollectConfig

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location(
        "import_adroit", root / "recipes" / "import_adroit.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    cfg = CollectConfig(env=ENV, data=_data(tmp_path, train_episodes=1, val_episodes=0),
                        tasks=["door"], progress=False)
    (path,) = recipe.run(cfg)
    assert path == dataset_dir(ENV, cfg.data)
    out = capsys.readouterr().out
    assert "door/vil_camera, train: 1 eps, 10 steps" in out
    replay = json.loads(out.split("replay: ", 1)[1].splitlines()[0])
    assert replay["modes"] == ["state"] and replay["max_deviation"] < 1e-5


def test_download_goes_through_minaris_client_and_its_failures_name_the_command(
        minari_root, tmp_path, monkeypatch):
    calls = []

    def offline(dataset_id, *args, **kwargs):
        calls.append(dataset_id)
        raise ConnectionError("no route to the hub")

    monkeypatch.setattr(minari, "download_dataset", offline)
    pen = dataclasses.replace(ENV, task="pen")
    with pytest.raises(DatasetNotFoundError, match=r"could not download Minari dataset "
                       r"D4RL/pen/expert-v2 \(ConnectionError.*minari download D4RL/pen/expert-v2"):
        import_minari_demos(pen, _data(tmp_path, download=True))
    assert calls == ["D4RL/pen/expert-v2"]
