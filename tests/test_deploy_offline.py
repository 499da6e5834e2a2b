"""Deploying a policy trained on an imported recording (recipes/bc_offline.py): no simulator.

The recordings are ray-cast scenes (tests/real_scene.py) seen by one or two calibrated
cameras, stored as uint16 millimetres; the deployed policy gets those stored frames.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
from real_scene import camera, one_camera, render, two_cameras
from scipy.spatial.transform import Rotation

from lift3d_rl import keys
from lift3d_rl.cameras import CameraRig
from lift3d_rl.config import (
    EncoderConfig,
    EvalConfig,
    HeadConfig,
    LoggerConfig,
    OfflineBCConfig,
    OptimConfig,
    PolicyConfig,
)
from lift3d_rl.data.recordings import (
    ImportSettings,
    RecordedEpisode,
    import_episodes,
    load_real_dataset,
)
from lift3d_rl.data.recordings.actions import ActionLayout, attach_action_stats
from lift3d_rl.deploy import CalibrationMismatchError, ObservationError, load_policy
from lift3d_rl.runs.checkpoint import DEPLOYMENT, load_checkpoint
from lift3d_rl.training.offline import train_offline
from lift3d_rl.weights import INTEGRITY_KEY, write_checkpoint


def _mm(depth_m: np.ndarray) -> np.ndarray:
    """Metric depth as a RealSense stores it: uint16 millimetres, 0 = no reading."""
    return np.where(np.isfinite(depth_m), np.round(depth_m * 1000), 0).astype(np.uint16)


def _recording(cal: CameraRig, n_eps: int = 4, steps: int = 6) -> list[RecordedEpisode]:
    """The box slides along x; the (quaternion) action follows it."""
    eps = []
    for e in range(n_eps):
        x = 0.02 * np.arange(steps) + 0.01 * e
        quat = Rotation.from_euler("z", 300 * x[:, None], degrees=True).as_quat()
        act = np.concatenate([np.stack([x, 0 * x, 0.2 + 0 * x], 1), quat,
                              (x > 0.06)[:, None].astype(float)], 1)
        eps.append(RecordedEpisode(
            index=e, source="mem", action=act, task="push",
            state=np.stack([x, x ** 2], 1).astype(np.float32),
            depth={c.name: np.stack([_mm(render(c, (v, 0.0))) for v in x]) for c in cal.cameras}))
    return eps


def _train(tmp, cal: CameraRig, name: str):
    eps = _recording(cal)
    ds = import_episodes(eps, tmp / f"{name}_ds", ImportSettings(
        num_points=64, crop_low=[-0.5, -0.5, 0.01], crop_high=[0.5, 0.5, 0.5],
        actions=ActionLayout(rotation="quat_xyzw"), val_episode_ids=[3]),
        calibration=cal, source={"format": "memory", "state_key": "observation.state"})
    run = tmp / f"{name}_run"
    train_offline(_small_offline_config(ds, run, epochs=2, replay_episodes=1))
    return ds, run, eps


def _small_offline_config(ds, run, *, epochs: int, replay_episodes: int) -> OfflineBCConfig:
    """A small PointNet run on dataset ``ds`` into ``run``."""
    return OfflineBCConfig(
        dataset=str(ds), run_dir=str(run),
        policy=PolicyConfig(encoder=EncoderConfig(name="pointnet_lite"),
                            head=HeadConfig(name="mlp", hidden=[32])),
        optim=OptimConfig(batch_size=8, epochs=epochs, lr=1e-3), eval=EvalConfig(every_epochs=1),
        logger=LoggerConfig(backend="csv", exp_name="offline"), replay_episodes=replay_episodes)


@pytest.fixture(scope="module")
def fused(tmp_path_factory):
    """A two-camera recording (fused clouds), imported and trained for 2 epochs."""
    return _train(tmp_path_factory.mktemp("deploy_offline"), two_cameras(), "fused")


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    return _train(tmp_path_factory.mktemp("deploy_offline1"), one_camera(), "single")


def _trained_model(run, ds):
    """The checkpoint's policy built as training built it (the reference)."""
    from lift3d_rl.models import make_policy_for_env

    data = load_real_dataset(ds)
    payload = load_checkpoint(run / "checkpoints" / "best.pt")
    cfg = OfflineBCConfig(policy=PolicyConfig(encoder=EncoderConfig(name="pointnet_lite"),
                                              head=HeadConfig(name="mlp", hidden=[32])))
    model = make_policy_for_env(cfg.policy, data.env_config(), data.specs())
    attach_action_stats(model, data.stats)
    model.load_state_dict(payload["model"])
    return model.eval(), data


def _physical(out) -> np.ndarray:
    p = out.physical
    return np.concatenate([p["position"], p["rotation_6d"], p["gripper"]], -1)


def _step(data, episode: int, step: int) -> int:
    ep, st = data.train.get(keys.EPISODE).reshape(-1), data.train.get(keys.STEP).reshape(-1)
    return int(((ep == episode) & (st == step)).nonzero()[0, 0])


def test_deployed_actions_are_the_trained_models_on_the_datasets_clouds(fused):
    """The recorded depth frames of both cameras -> act == the model on the stored cloud."""
    ds, run, eps = fused
    model, data = _trained_model(run, ds)
    policy = load_policy(run)
    names = ["left", "right"]
    for e, t in [(0, 0), (1, 3), (2, 5)]:
        row = _step(data, e, t)
        with torch.no_grad():
            ref = model(data.train[row:row + 1].exclude(keys.ACTION)).get(keys.ACTION)
        ref_phys = data.stats.denormalize(ref)[0].numpy()
        policy.reset()
        out = policy.act({"depth": {n: eps[e].depth[n][t] for n in names},
                          "robot_state": eps[e].state[t]})
        assert int(out.num_valid_points[0]) == int(data.train.get(keys.NUM_VALID_POINTS)[row, 0])
        np.testing.assert_allclose(out.action, ref[0].numpy(), atol=1e-5)
        np.testing.assert_allclose(_physical(out), ref_phys, atol=1e-5)
        # the recording's own columns: position, quaternion (xyzw), gripper
        np.testing.assert_allclose(out.physical["recorded"],
                                   data.layout.from_training(ref_phys[None])[0], atol=1e-5)
    # a batch of two robots: each row as its single call
    policy.reset()
    batch = policy.act({"depth": {n: np.stack([eps[0].depth[n][1], eps[2].depth[n][4]])
                                  for n in names},
                        "robot_state": np.stack([eps[0].state[1], eps[2].state[4]])})
    for b, (e, t) in enumerate([(0, 1), (2, 4)]):
        policy.reset()
        one = policy.act({"depth": {n: eps[e].depth[n][t] for n in names},
                          "robot_state": eps[e].state[t]})
        np.testing.assert_allclose(batch.action[b], one.action, atol=1e-5)


def test_metadata_reports_the_recordings_setup(fused):
    ds, run, _ = fused
    meta = load_policy(run).metadata()
    assert meta["suite"] == "real" and meta["camera"] == "left+right"
    assert sorted(meta["calibration"]["cameras"]) == ["left", "right"]
    assert meta["calibration"]["frame"] == "world"
    assert meta["calibration"]["cameras"]["left"]["depth_scale"] == 0.001
    assert meta["observation"]["depth"]["cameras"]["right"]["shape"] == [48, 64]
    assert meta["crop_box"]["low"] == [-0.5, -0.5, 0.01]
    assert meta["num_points"] == 64 and meta["recording"]["fps_method"] == "bucket"
    action = meta["action"]
    assert [g["name"] for g in action["groups"]] == ["position", "rotation_6d", "gripper"]
    assert action["layout"]["rotation"] == "quat_xyzw" and action["recorded_shape"] == [8]
    stats = load_real_dataset(ds).stats.offset_scale()
    np.testing.assert_allclose(action["offset"], stats[0].numpy(), rtol=1e-6)
    np.testing.assert_allclose(action["scale"], stats[1].numpy(), rtol=1e-6)
    assert "observation.state" in meta["observation"]["robot_state"]["units"]


def test_loads_from_the_checkpoint_alone_without_dataset_or_simulator(fused, tmp_path,
                                                                     monkeypatch):
    """Only best.pt copied, the dataset moved away, any env build fails: it loads and acts."""
    import lift3d_rl.envs
    import lift3d_rl.envs.adroit
    import lift3d_rl.envs.metaworld

    ds, run, eps = fused
    expected = load_policy(run).act({"depth": {n: eps[1].depth[n][2] for n in ("left", "right")},
                                     "robot_state": eps[1].state[2]}).action

    def no_env(*args, **kwargs):
        raise AssertionError("an offline run must not build a simulator env")

    monkeypatch.setattr(lift3d_rl.envs, "make_env", no_env)
    # every suite env is built by these two, however a caller bound make_env
    monkeypatch.setattr(lift3d_rl.envs.metaworld, "make_raw_metaworld", no_env)
    monkeypatch.setattr(lift3d_rl.envs.adroit, "make_raw_adroit", no_env)
    alone = tmp_path / "best.pt"
    shutil.copy(run / "checkpoints" / "best.pt", alone)
    away = tmp_path / "moved_dataset"
    ds.rename(away)
    try:
        policy = load_policy(alone, env_factory=no_env)
        out = policy.act({"depth": {n: eps[1].depth[n][2] for n in ("left", "right")},
                          "robot_state": eps[1].state[2]})
    finally:
        away.rename(ds)
    np.testing.assert_array_equal(out.action, expected)


def test_an_older_offline_checkpoint_reads_its_dataset_or_names_it(fused, tmp_path):
    ds, run, eps = fused
    payload = load_checkpoint(run / "checkpoints" / "best.pt")
    assert payload[DEPLOYMENT]["calibration"]["cameras"]["left"]["depth_scale"] == 0.001
    old = {k: v for k, v in payload.items() if k not in (DEPLOYMENT, INTEGRITY_KEY)}
    write_checkpoint(old, tmp_path / "old.pt")
    obs = {"depth": {n: eps[0].depth[n][0] for n in ("left", "right")},
           "robot_state": eps[0].state[0]}
    np.testing.assert_array_equal(load_policy(tmp_path / "old.pt").act(obs).action,
                                  load_policy(run).act(obs).action)
    away = tmp_path / "gone"
    ds.rename(away)
    try:
        with pytest.raises(FileNotFoundError, match="restore the dataset at that path"):
            load_policy(tmp_path / "old.pt")
    finally:
        away.rename(ds)


def test_another_calibration_is_refused_unless_accepted(fused):
    ds, run, eps = fused
    obs = {"depth": {n: eps[0].depth[n][2] for n in ("left", "right")},
           "robot_state": eps[0].state[2]}
    policy = load_policy(run)
    cal = policy.run_camera
    moved = CameraRig((camera("left", (0.65, 0.05, 0.6)), cal["right"]))
    with pytest.raises(CalibrationMismatchError, match="left: camera position"):
        policy.act(obs, calibration=moved)
    with pytest.raises(CalibrationMismatchError, match="accept_calibration=True"):
        load_policy(run, calibration=moved.to_dict())
    accepted = policy.act(obs, calibration=moved, accept_calibration=True)
    assert accepted.action.shape == (10,)
    again = load_policy(run, calibration=moved, accept_calibration=True)
    np.testing.assert_allclose(again.act(obs).action, accepted.action, atol=1e-6)
    # the same cameras listed in another order: the same calibration, fused in the run's order
    swapped = CameraRig((cal["right"], cal["left"]))
    np.testing.assert_array_equal(policy.act(obs, calibration=swapped).action,
                                  policy.act(obs).action)
    with pytest.raises(ObservationError, match=r"trained on \['left', 'right'\]"):
        policy.act(obs, calibration=CameraRig((cal["left"],)))
    with pytest.raises(ObservationError, match=r"fuses the cameras \['left', 'right'\]"):
        policy.act({"depth": eps[0].depth["left"][2], "robot_state": eps[0].state[2]})
    with pytest.raises(ObservationError, match=r"missing \['right'\]"):
        policy.act({"depth": {"left": eps[0].depth["left"][2]}, "robot_state": eps[0].state[2]})
    with pytest.raises(ObservationError, match="camera 'right' is 24x64"):
        policy.act({"depth": {"left": eps[0].depth["left"][2],
                              "right": eps[0].depth["right"][2][:24]},
                    "robot_state": eps[0].state[2]})
    with pytest.raises(ObservationError, match="depth_scale"):  # metres given as millimetres
        policy.act({"depth": {n: eps[0].depth[n][2].astype(np.float32) / 1000
                              for n in ("left", "right")}, "robot_state": eps[0].state[2]})


def test_one_camera_run_takes_a_bare_depth_frame_and_its_calibration(single):
    from lift3d_rl.cameras import CameraCalibration as OneCamera

    ds, run, eps = single
    model, data = _trained_model(run, ds)
    policy = load_policy(run)
    row = _step(data, 1, 4)
    with torch.no_grad():
        ref = model(data.train[row:row + 1].exclude(keys.ACTION)).get(keys.ACTION)
    out = policy.act({"depth": eps[1].depth["front"][4], "robot_state": eps[1].state[4]})
    np.testing.assert_allclose(_physical(out), data.stats.denormalize(ref)[0].numpy(), atol=1e-5)
    # the dataset's own cloud of that step as a ready cloud: cropped and sampled as recorded
    # clouds are at import (64 of 64 points: reordered), the same action
    ready = policy.act({"point_cloud": data.train.get(keys.POINT_CLOUD)[row].numpy(),
                        "robot_state": eps[1].state[4]})
    np.testing.assert_allclose(ready.action, out.action, atol=1e-5)
    # the one camera in deploy's layout (K, camera_to_world, depth_scale) is the same camera
    front = policy.run_camera["front"]
    same = OneCamera.from_matrices([[front.fx, 0, front.cx], [0, front.fy, front.cy], [0, 0, 1]],
                                   front.camera_to_world, front.width, front.height,
                                   depth_scale=0.001, max_depth=3.0)
    np.testing.assert_array_equal(
        policy.act({"depth": eps[1].depth["front"][4], "robot_state": eps[1].state[4]},
                   calibration=same.to_dict()).action, out.action)
    with pytest.raises(CalibrationMismatchError, match="fx"):
        policy.act({"depth": eps[1].depth["front"][4], "robot_state": eps[1].state[4]},
                   calibration=same.replace(fx=70.0))


@pytest.mark.parametrize("bad", ["outside_the_box", "nan"])
def test_a_cloud_of_exactly_num_points_still_goes_through_the_crop(single, bad):
    """A cloud of ``num_points`` points is only taken as ready when every point is finite
    and inside the crop box; otherwise it is cropped and sampled like any other cloud."""
    ds, run, eps = single
    data = load_real_dataset(ds)
    policy = load_policy(run)
    row = _step(data, 2, 3)
    cloud = data.train.get(keys.POINT_CLOUD)[row].numpy()
    assert cloud.shape == (policy.num_points, 3) and np.isfinite(cloud).all()
    state = eps[2].state[3]
    spoilt = cloud.copy()
    spoilt[[3, 17, 30, 41, 60]] = ([0.0, 0.0, 2.0] if bad == "outside_the_box"
                                   else [np.nan, 0.0, 0.1])
    out = policy.act({"point_cloud": spoilt, "robot_state": state})
    assert int(out.num_valid_points[0]) == policy.num_points - 5
    assert np.isfinite(out.action).all()
    kept = np.delete(cloud, [3, 17, 30, 41, 60], axis=0)  # the 59 good points alone
    np.testing.assert_allclose(
        out.action, policy.act({"point_cloud": kept, "robot_state": state}).action, atol=1e-6)
    ready = policy.act({"point_cloud": cloud, "robot_state": state})
    assert int(ready.num_valid_points[0]) == policy.num_points


def test_the_server_answers_for_an_offline_run(fused):
    from lift3d_rl.serve.client import PolicyClient, PolicyServerError
    from lift3d_rl.serve.server import PolicyServer

    ds, run, eps = fused
    policy = load_policy(run, torch_threads=1)
    obs = {"depth": {n: eps[2].depth[n][3] for n in ("left", "right")},
           "robot_state": eps[2].state[3]}
    expected = load_policy(run).act(obs)
    with PolicyServer(policy, host="127.0.0.1", port=0) as server, \
            PolicyClient(server.url, timeout=120) as client:
        assert client.metadata["suite"] == "real"
        assert sorted(client.metadata["calibration"]["cameras"]) == ["left", "right"]
        client.reset()
        out = client.act(obs, calibration=client.metadata["calibration"])
        np.testing.assert_allclose(out["action"], expected.action, atol=1e-6)
        np.testing.assert_allclose(out["physical"]["recorded"], expected.physical["recorded"],
                                   atol=1e-6)
        with pytest.raises(PolicyServerError, match="fuses"):
            client.act({"depth": eps[2].depth["left"][3], "robot_state": eps[2].state[3]})
        assert client.health()["status"] == "ok"  # still serving


def test_a_dp3_offline_run_deploys_with_its_history_and_chunks(single, tmp_path):
    """A diffusion policy on the same recording: the deployed chunks are the trained model's
    own, sampled from the dataset's clouds with the observation history and seed."""
    from lift3d_rl.config import DiffusionConfig
    from lift3d_rl.models import make_policy_for_env

    ds, _, eps = single
    policy_cfg = PolicyConfig(name="diffusion", encoder=EncoderConfig(name="dp3_encoder"),
                              diffusion=DiffusionConfig(horizon=4, obs_steps=2, action_steps=2,
                                                        down_dims=[16, 32], inference_steps=2,
                                                        state_mlp=[16], ema=False))
    train_offline(OfflineBCConfig(
        dataset=str(ds), run_dir=str(tmp_path / "run"), policy=policy_cfg,
        optim=OptimConfig(batch_size=8, epochs=1), logger=LoggerConfig(backend="csv"),
        replay_episodes=1))
    policy = load_policy(tmp_path / "run", seed=3)
    outs = [policy.act({"depth": eps[0].depth["front"][t], "robot_state": eps[0].state[t]})
            for t in range(4)]
    assert [int(o.chunk_step[0]) for o in outs] == [0, 1, 0, 1]
    assert outs[0].chunk.shape == (2, 10) and outs[0].physical["recorded"].shape == (8,)
    for o in outs:
        np.testing.assert_array_equal(o.action, o.chunk[int(o.chunk_step[0])])
    np.testing.assert_array_equal(outs[1].chunk, outs[0].chunk)  # step 1 executes chunk 0
    # the reference: the checkpoint's model as training built it, on the dataset's stored
    # clouds, with the history the env keeps (the first step repeated at the start) and
    # the same seeded noise, drawn in the same order
    data = load_real_dataset(ds)
    model = make_policy_for_env(policy_cfg, data.env_config(), data.specs())
    attach_action_stats(model, data.stats)
    model.load_state_dict(load_checkpoint(tmp_path / "run" / "checkpoints" / "best.pt")["model"])
    model.eval()
    model.diffusion.generator = torch.Generator().manual_seed(3)
    rows = [_step(data, 0, t) for t in range(4)]
    clouds, states = data.train.get(keys.POINT_CLOUD), data.train.get(keys.ROBOT_STATE)
    for t, history in ((0, [0, 0]), (2, [1, 2])):
        idx = [rows[h] for h in history]
        with torch.no_grad():
            ref = model.diffusion(clouds[idx][None], states[idx][None])[0].numpy()
        np.testing.assert_allclose(outs[t].chunk, ref, atol=1e-5)
        np.testing.assert_allclose(_physical(outs[t]),
                                   data.stats.denormalize(torch.from_numpy(ref[0])).numpy(),
                                   atol=1e-5)
    assert not np.allclose(outs[2].chunk, outs[0].chunk)  # a new chunk from a new history


def test_a_run_on_dp3_clouds_recorded_in_millimetres_takes_the_recorders_clouds(tmp_path):
    """A DP3 buffer of millimetre clouds imported with --cloud-scale 0.001: the deployed
    policy takes the robot's clouds in millimetres too (as its recorder records them) and
    acts as the trained model does on the stored (metre) clouds."""
    import zarr
    from test_data_import_real import LENGTHS, _write_dp3

    from lift3d_rl.data.recordings.dp3_zarr import import_zarr

    src, cloud = _write_dp3(tmp_path / "buf.zarr", 3, channels=3)
    mm = cloud * 1000 + np.array([400.0, 0, 300], dtype=np.float32)  # a rig ~0.5 m away
    zarr.open_group(str(src), mode="r+")["data/point_cloud"][:] = mm
    ds = import_zarr(src, tmp_path / "ds", ImportSettings(
        num_points=32, crop_low=[0.05, -0.5, 0.0], crop_high=[1.0, 0.5, 0.6], val_episodes=1),
        cloud_scale=0.001)
    run = tmp_path / "run"
    train_offline(_small_offline_config(ds, run, epochs=1, replay_episodes=0))
    model, data = _trained_model(run, ds)
    policy = load_policy(run)
    assert policy.cloud_scale == 0.001
    units = policy.metadata()["observation"]["point_cloud"]
    assert units["cloud_scale"] == 0.001 and "value * 0.001 = m" in units["units"]
    state = zarr.open_group(str(src), mode="r")["data/state"]
    episode = int(data.train.get(keys.EPISODE)[0])
    start = int(np.concatenate([[0], np.cumsum(LENGTHS)])[episode])
    for t in (0, 3):
        row = _step(data, episode, t)
        with torch.no_grad():
            ref = model(data.train[row:row + 1].exclude(keys.ACTION)).get(keys.ACTION)
        policy.reset()
        out = policy.act({"point_cloud": mm[start + t], "robot_state": state[start + t]})
        assert int(out.num_valid_points[0]) == int(data.train.get(keys.NUM_VALID_POINTS)[row, 0])
        np.testing.assert_allclose(out.action, ref[0].numpy(), atol=1e-5)
    # the same cloud already in metres is not what this run's robot sends: nothing of it
    # lies in the crop box, and the error names the scale
    with pytest.raises(ObservationError, match=r"value \* 0.001 = metres.*--cloud-scale"):
        policy.act({"point_cloud": mm[0] * 0.001, "robot_state": state[0]})
