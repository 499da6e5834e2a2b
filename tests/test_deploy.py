"""``lift3d_rl.deploy``: a checkpoint acts on depth frames exactly as collector evaluation did.

Tiny random-init MetaWorld checkpoints (Lift3D, PointNet, DP3) are evaluated by the usual
collector evaluation with a recorder as the env's last transform (the depth frame, robot
state and camera of every step, and the action the env received); the deployed policy is
then fed those frames step by step and must return the same actions, bit for bit.
"""

from __future__ import annotations

import shutil
import warnings

import numpy as np
import pytest
import torch
from deploy_helpers import IMAGE, POINTS, evaluate_recorded, write_checkpoint

from lift3d_rl.cameras import CameraCalibration
from lift3d_rl.deploy import (
    CalibrationMismatchError,
    ObservationError,
    load_policy,
)
from lift3d_rl.runs import checkpoint as ckpt
from lift3d_rl.weights import CheckpointCorruptedError

pytestmark = pytest.mark.mujoco
KINDS = ("lift3d", "pointnet", "dp3")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """``{kind: (run_dir, eval result, recorded steps)}``, made once per module."""
    root = tmp_path_factory.mktemp("deploy")
    out = {}
    for kind in KINDS:
        run = write_checkpoint(kind, root / kind)
        result, log = evaluate_recorded(run, dp3_seed=0)
        out[kind] = (run, result, log)
    return out


def _steps(log):
    """The recorded steps that the policy acted on (the last frame has no action)."""
    return [r for r in log if "action" in r]


def _observation(rec):
    return {"depth": rec["depth"], "robot_state": rec["robot_state"]}


@pytest.mark.parametrize("kind", KINDS)
def test_act_returns_the_actions_of_collector_evaluation(runs, kind):
    run, result, log = runs[kind]
    steps = _steps(log)
    assert len(steps) >= result["episodes"][0]["length"] > 0
    policy = load_policy(run, seed=0, torch_threads=1)
    if kind == "dp3":
        # The collector runs the policy once on the first observation to learn its output
        # keys, which draws one noise sample; a throw-away session does the same.
        policy.session().act(_observation(steps[0]))
    for i, rec in enumerate(steps):
        if rec["reset"]:
            policy.reset()
        # three ways to give the camera: the simulator's matrices, a calibration dict
        # (intrinsics + camera_to_world, as a robot sends it), the run's own (none)
        calibration = {"lift3d": rec["camera"],
                       "pointnet": CameraCalibration.from_pinhole(rec["camera"]).to_dict(),
                       "dp3": None}[kind]
        out = policy.act(_observation(rec), calibration=calibration)
        assert np.array_equal(out.action, rec["action"]), (kind, i, out.action, rec["action"])
        assert out.action.dtype == np.float32 and out.action.shape == (4,)
        if kind == "dp3":
            assert out.chunk.shape == (4, 4) and out.chunk_step.item() == i % 4
            assert np.array_equal(out.chunk[out.chunk_step.item()], out.action)
        else:
            assert out.chunk is None


def test_a_ready_point_cloud_gives_the_same_actions(runs):
    run, _, log = runs["pointnet"]
    policy = load_policy(run)
    for rec in _steps(log)[:4]:
        out = policy.act({"point_cloud": rec["point_cloud"], "robot_state": rec["robot_state"]})
        assert np.array_equal(out.action, rec["action"])
    # an unsampled cloud (every pixel, NaN rows included) is cropped and sampled first
    from lift3d_rl.cameras import backproject

    rec = _steps(log)[0]
    dense = backproject(rec["depth"], rec["camera"])
    out = policy.act({"point_cloud": dense, "robot_state": rec["robot_state"]})
    assert np.array_equal(out.action, rec["action"])


@pytest.mark.parametrize("bad", ["outside_the_box", "nan"])
def test_a_cloud_of_exactly_num_points_with_bad_points_is_cropped_first(runs, bad):
    """The ready-cloud shortcut takes a cloud of ``num_points`` points as is only when all
    of them are finite and inside the crop box (here 5 are not: 123 valid points)."""
    run, _, log = runs["pointnet"]
    policy = load_policy(run)
    rec = _steps(log)[0]
    cloud = np.asarray(rec["point_cloud"], dtype=np.float32)
    assert cloud.shape == (POINTS, 3) and np.isfinite(cloud).all()
    rows = [2, 40, 41, 90, 127]
    spoilt = cloud.copy()
    spoilt[rows] = [0.0, 0.6, 5.0] if bad == "outside_the_box" else [np.nan, 0.6, 0.1]
    out = policy.act({"point_cloud": spoilt, "robot_state": rec["robot_state"]})
    assert int(out.num_valid_points[0]) == POINTS - 5
    assert np.isfinite(out.action).all()
    kept = np.delete(cloud, rows, axis=0)
    np.testing.assert_array_equal(
        out.action, policy.act({"point_cloud": kept, "robot_state": rec["robot_state"]}).action)


def test_physical_units_follow_the_simulator(runs):
    run, _, log = runs["pointnet"]
    policy = load_policy(run)
    rec = _steps(log)[0]
    out = policy.act(_observation(rec))
    clipped = np.clip(out.action, -1, 1)
    np.testing.assert_allclose(out.physical["ee_displacement"], clipped[:3] / 100, rtol=1e-6)
    np.testing.assert_allclose(out.physical["gripper"], clipped[3:])
    meta = policy.metadata()
    assert meta["observation"]["depth"]["shape"] == [IMAGE, IMAGE]
    assert meta["observation"]["robot_state"]["shape"] == [4]
    assert meta["action"]["groups"][0]["unit"] == "m" and meta["num_points"] == POINTS
    assert (CameraCalibration.from_dict(meta["calibration"])
            == CameraCalibration.from_pinhole(rec["camera"]))


def test_batched_act_matches_single_and_resets_per_robot(runs):
    run, _, log = runs["dp3"]
    steps = _steps(log)
    single = load_policy(run, seed=0, torch_threads=1)
    ones = [single.act(_observation(r)).action for r in steps[:2]]
    batched = load_policy(run, seed=0, torch_threads=1)
    pair = {"depth": np.stack([steps[0]["depth"], steps[0]["depth"]]),
            "robot_state": np.stack([steps[0]["robot_state"]] * 2)}
    out = batched.act(pair)
    assert out.action.shape == (2, 4) and out.chunk.shape == (2, 4, 4)
    assert out.num_valid_points.shape == (2, 1)
    np.testing.assert_allclose(out.action[0], ones[0], atol=1e-5)  # same noise for row 0
    batched.reset([1])  # robot 1 starts a new episode: a new chunk for it alone
    out2 = batched.act(pair)
    assert out2.chunk_step.reshape(-1).tolist() == [1, 0]
    np.testing.assert_array_equal(out2.chunk[0], out.chunk[0])
    with pytest.raises(ObservationError, match="call reset"):
        batched.act(_observation(steps[0]))


def test_bad_observations_are_named(runs):
    run, _, log = runs["pointnet"]
    policy = load_policy(run)
    rec = _steps(log)[0]
    with pytest.raises(ObservationError, match=r"lacks 'robot_state' \(4,\)"):
        policy.act({"depth": rec["depth"]})
    with pytest.raises(ObservationError, match=r"lacks 'depth' \(H, W\) or 'point_cloud'"):
        policy.act({"robot_state": rec["robot_state"]})
    with pytest.raises(ObservationError, match=r"unknown observation keys \['depht'\]"):
        policy.act({"depht": rec["depth"], "robot_state": rec["robot_state"]})
    with pytest.raises(ObservationError, match=r"depth image is 32x64 .* 64x64 .*image_size=64"):
        policy.act({"depth": rec["depth"][:32], "robot_state": rec["robot_state"]})
    with pytest.raises(ObservationError, match=r"'robot_state' must have shape \(4,\)"):
        policy.act({"depth": rec["depth"], "robot_state": rec["robot_state"][:3]})
    with pytest.raises(ObservationError, match="disagree on the batch size"):
        policy.act({"depth": rec["depth"][None], "robot_state": rec["robot_state"]})
    millimetres = (rec["depth"] * 1000).astype(np.uint16)  # read as metres: nothing in the box
    with pytest.raises(ObservationError, match="depth_scale"):
        policy.act({"depth": millimetres, "robot_state": rec["robot_state"]})
    cal = CameraCalibration.from_pinhole(rec["camera"]).replace(depth_scale=0.001)
    out = policy.act({"depth": millimetres, "robot_state": rec["robot_state"]}, calibration=cal)
    assert out.num_valid_points.item() > 0.8 * policy.act(_observation(rec)).num_valid_points.item()


def test_a_calibration_unlike_the_runs_is_refused_unless_accepted(runs):
    run, _, log = runs["pointnet"]
    rec = _steps(log)[0]
    cal = CameraCalibration.from_pinhole(rec["camera"])
    pose = cal.pose
    pose[:3, 3] += [0.05, 0.0, 0.0]
    moved = cal.replace(camera_to_world=tuple(map(tuple, pose)))
    policy = load_policy(run)
    with pytest.raises(CalibrationMismatchError, match=r"5\.0 cm apart.*accept_calibration"):
        policy.act(_observation(rec), calibration=moved)
    with pytest.raises(CalibrationMismatchError, match="fx"):
        policy.act(_observation(rec), calibration=cal.replace(fx=cal.fx * 1.1))
    policy.act(_observation(rec), calibration=moved, accept_calibration=True)
    with pytest.raises(CalibrationMismatchError):
        load_policy(run, calibration=moved)
    accepted = load_policy(run, calibration=moved.to_dict(), accept_calibration=True)
    accepted.act(_observation(rec))  # the given camera is now the default
    assert accepted.metadata()["calibration"] == moved.to_dict()


def test_damaged_missing_and_old_checkpoints(runs, tmp_path):
    run, _, log = runs["pointnet"]
    best = run / "checkpoints" / "best.pt"
    bad = tmp_path / "bad" / "checkpoints"
    bad.mkdir(parents=True)
    data = bytearray(best.read_bytes())
    data[len(data) // 2] ^= 0xFF
    (bad / "best.pt").write_bytes(bytes(data))
    with pytest.raises(CheckpointCorruptedError, match="corrupted"):
        load_policy(bad.parent)
    (bad / "best.pt").rename(bad / "last.pt")
    with pytest.raises(FileNotFoundError, match=r"without checkpoints/best\.pt.*last\.pt"):
        load_policy(bad.parent)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_policy(tmp_path / "nowhere.pt")
    # format 1 (no digest) with the pre-LoRAConfig flat keys: upgraded, loaded, warned
    payload = torch.load(best, weights_only=True)
    payload.pop(ckpt.INTEGRITY_KEY)
    payload["format_version"] = 1
    enc = payload["config"]["policy"]["encoder"]
    lora = enc.pop("lora")
    enc["lora_rank"], enc["lora_alpha"], enc["lora_dropout"] = (lora["rank"], lora["alpha"],
                                                                 lora["dropout"])
    old = tmp_path / "old.pt"
    torch.save(payload, old)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        policy = load_policy(old)
    assert any("format 1" in str(w.message) for w in caught)
    rec = _steps(log)[0]
    assert np.array_equal(policy.act(_observation(rec)).action, rec["action"])


def test_action_statistics_in_the_checkpoint_give_physical_units(runs, tmp_path):
    """A run trained on normalised actions stores per-dimension stats with the model
    (``action_normalizer.offset`` / ``.scale``): ``physical`` undoes the normalisation."""
    run, _, log = runs["pointnet"]
    payload = torch.load(run / "checkpoints" / "best.pt", weights_only=True)
    offset, scale = torch.tensor([0.4, 0.0, 0.3, 0.5]), torch.tensor([0.1, 0.2, 0.05, 0.5])
    payload["model"]["action_normalizer.offset"] = offset
    payload["model"]["action_normalizer.scale"] = scale
    payload.pop(ckpt.INTEGRITY_KEY)
    ckpt.write_checkpoint(payload, tmp_path / "stats.pt")
    policy = load_policy(tmp_path / "stats.pt")
    rec = _steps(log)[0]
    out = policy.act(_observation(rec))
    assert np.array_equal(out.action, rec["action"])  # the network is unchanged
    np.testing.assert_allclose(out.physical["action"], offset + scale * out.action, rtol=1e-6)
    assert policy.metadata()["action"]["offset"] == pytest.approx(offset.tolist())


def test_calibration_file_in_the_run_directory_is_the_runs_camera(runs, tmp_path):
    run, _, log = runs["pointnet"]
    rec = _steps(log)[0]
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    cal = CameraCalibration.from_pinhole(rec["camera"])
    cal.save(copy / "calibration.json")
    policy = load_policy(copy)
    assert policy.run_camera == cal
    assert np.array_equal(policy.act(_observation(rec)).action, rec["action"])


# --- calibrations, no simulator -------------------------------------------------------------


def _pose(rot, pos):
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rot, pos
    return pose


def test_general_intrinsics_back_project_to_the_pinhole_formula():
    from lift3d_rl.cameras import backproject

    rot = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # OpenCV axes: looks along +y
    cal = CameraCalibration.from_matrices([[30, 0, 20.3], [0, 28, 11.7], [0, 0, 1]],
                                          _pose(rot, [0.1, -0.2, 0.3]), width=40, height=30)
    depth = np.full((30, 40), 2.0, dtype=np.float32)
    pts = backproject(depth, cal.camera()).reshape(30, 40, 3)
    u, v = 33, 7
    cam = 2.0 * np.array([(u - 20.3) / 30, (v - 11.7) / 28, 1.0])
    np.testing.assert_allclose(pts[v, u], rot @ cam + [0.1, -0.2, 0.3], atol=1e-5)
    gl = CameraCalibration.from_matrices(cal.intrinsics, _pose(rot @ np.diag([1, -1, -1]),
                                                               [0.1, -0.2, 0.3]),
                                         width=40, height=30, convention="opengl")
    np.testing.assert_array_equal(backproject(depth, gl.camera()).reshape(30, 40, 3), pts)


def test_calibration_round_trips_and_errors(tmp_path):
    k = np.diag([500.0, 510.0, 1.0]) + [[0, 0, 320], [0, 0, 240], [0, 0, 0]]
    cal = CameraCalibration.from_matrices(k, np.eye(4), 640, 480, depth_scale=0.001,
                                          max_depth=3.0)
    assert CameraCalibration.from_dict(cal.to_dict()) == cal
    assert CameraCalibration.load(cal.save(tmp_path / "cam.json")) == cal
    (tmp_path / "cam.yaml").write_text(
        "width: 640\nheight: 480\nfx: 500\nfy: 510\ncx: 320\ncy: 240\n"
        "camera_to_world: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\ndepth_scale: 0.001\n"
        "max_depth: 3.0\n")
    assert CameraCalibration.load(tmp_path / "cam.yaml") == cal
    entry = {"name": "front", "key": "observation.images.depth", "image_size": [480, 640],
             "intrinsics": {"fx": 500, "fy": 510, "cx": 320, "cy": 240}, "convention": "ros",
             "camera_to_world": np.eye(4).tolist(), "depth_scale": 0.001,
             "depth_range": [0.0, 3.0]}  # a dataset calibration file's camera entry
    assert CameraCalibration.from_dict(entry) == cal
    with pytest.raises(ValueError, match="lacks.*camera_to_world"):
        CameraCalibration.from_dict({"width": 1, "height": 1, "fx": 1, "fy": 1, "cx": 0, "cy": 0})
    with pytest.raises(ValueError, match="unknown calibration entries"):
        CameraCalibration.from_dict({**cal.to_dict(), "focal": 1})
    with pytest.raises(ValueError, match="rotation"):
        CameraCalibration.from_matrices(np.eye(3), np.diag([2.0, 1, 1, 1]), 4, 4)
    with pytest.raises(ValueError, match="convention"):
        cal.replace(convention="ros")
    assert cal.differences(cal) == []
    turned = _pose(np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]]), [0, 0, 0])
    diffs = cal.differences(cal.replace(camera_to_world=tuple(map(tuple, turned))))
    assert diffs == ["camera orientation 90.00 degrees apart"]
