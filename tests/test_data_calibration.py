"""CameraRig files and 7-DoF action representation/normalisation of real recordings."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from lift3d_rl.cameras import (
    CalibrationError,
    CameraCalibration,
    CameraRig,
    PinholeCamera,
    backproject,
    check_depth_units,
)
from lift3d_rl.data.recordings.actions import (
    ActionLayout,
    ActionStats,
    action_errors,
    action_stats_from_state_dict,
    attach_action_stats,
    rot6d_to_matrix,
    rotation_loss,
)


def _sim_camera(upside_down: bool) -> PinholeCamera:
    # looking down -z of the world with the camera's up axis tilted up or down
    rot = Rotation.from_euler("xyz", [0.3, -0.2, 0.1 + (np.pi if upside_down else 0)]).as_matrix()
    cam = PinholeCamera.from_arrays(45.0, 12, 16, [0.1, 0.5, 1.2], rot)
    assert cam.upside_down == (bool(rot[2, 1] < 0))
    return cam


@pytest.mark.parametrize("upside_down", [False, True])
def test_sim_camera_written_as_opencv_back_projects_identically(upside_down, tmp_path):
    cam = _sim_camera(upside_down)
    cal = CameraCalibration.from_pinhole(cam, "front")
    path = CameraRig((cal,)).save(tmp_path / "cal.yaml")
    loaded = CameraRig.load(path)
    depth = np.random.default_rng(0).uniform(0.5, 1.5, (12, 16)).astype(np.float32)
    np.testing.assert_allclose(backproject(depth, loaded.pinholes()[0]), backproject(depth, cam),
                               atol=2e-6)


def test_opengl_and_opencv_conventions_agree():
    cv = CameraCalibration.from_pinhole(_sim_camera(False), "a")
    gl_m = cv.camera_to_world.copy()
    gl_m[:3, :3] = cv.rotation_opengl
    gl = CameraCalibration(name="a", height=12, width=16, fx=cv.fx, fy=cv.fy, cx=cv.cx,
                           cy=cv.cy, camera_to_world=gl_m, convention="opengl")
    depth = np.full((12, 16), 0.8, np.float32)
    np.testing.assert_allclose(backproject(depth, gl.camera()), backproject(depth, cv.camera()),
                               atol=1e-6)


def test_camera_frame_option_gives_opencv_optical_frame():
    cal = CameraCalibration.from_pinhole(_sim_camera(False), "a")
    pts = backproject(np.full((12, 16), 2.0, np.float32), cal.camera(frame="camera"))
    np.testing.assert_allclose(pts[:, 2], 2.0, atol=1e-6)  # +z forward
    centre = pts.reshape(12, 16, 3)
    assert centre[0, 8, 1] < 0 < centre[-1, 8, 1]  # +y down the image
    assert centre[6, 0, 0] < 0 < centre[6, -1, 0]  # +x right


def test_scaled_intrinsics_keep_the_geometry():
    cal = CameraCalibration.from_pinhole(_sim_camera(False), "a")
    half = cal.scaled(6, 8)
    full = backproject(np.ones((12, 16), np.float32), cal.camera()).reshape(12, 16, 3)
    small = backproject(np.ones((6, 8), np.float32), half.camera()).reshape(6, 8, 3)
    # a half-size pixel covers 2x2 full pixels: its ray is their mean ray
    np.testing.assert_allclose(small, full.reshape(6, 2, 8, 2, 3).mean((1, 3)), atol=1e-5)


def test_missing_and_malformed_calibration_errors(tmp_path):
    with pytest.raises(CalibrationError, match="no calibration file.*--calibration"):
        CameraRig.load(tmp_path / "nope.yaml", dataset="/data/set")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"cameras": {"front": {"image_size": [4, 4]}}}))
    with pytest.raises(CalibrationError, match=r"bad.json: camera 'front' has no 'depth_scale'"):
        CameraRig.load(bad)
    bad.write_text(json.dumps({"cameras": {"front": {
        "image_size": [4, 4], "depth_scale": 0.001, "K": np.eye(3).tolist(),
        "camera_to_world": np.diag([1.0, 1, -1, 1]).tolist()}}}))
    with pytest.raises(CalibrationError, match="determinant -1.000: a reflection"):
        CameraRig.load(bad)
    bad.write_text(json.dumps({"cameras": {"front": {
        "image_size": [4, 4], "depth_scale": 0.001, "K": np.eye(3).tolist(), "convention": "x"}}}))
    with pytest.raises(CalibrationError, match="unknown convention"):
        CameraRig.load(bad)


def test_depth_unit_and_size_checks():
    cal = CameraCalibration(name="front", height=4, width=5, fx=3, fy=3, cx=2, cy=1.5,
                            depth_scale=1.0)
    mm = np.full((4, 5), 800, np.uint16)
    with pytest.raises(CalibrationError, match="millimetres read as metres.*depth_scale: 0.001"):
        check_depth_units(mm, cal, source="ep0.png", calibration_file="cal.yaml")
    with pytest.raises(CalibrationError, match="ep0.png.*are 4x4.*image_size \\[4, 5\\]"):
        check_depth_units(mm[:, :4], cal, source="ep0.png")
    ok = CameraCalibration(name="front", height=4, width=5, fx=3, fy=3, cx=2, cy=1.5)
    check_depth_units(mm, ok, source="ep0.png")  # 0.8 m: fine
    with pytest.raises(CalibrationError, match="no valid depth"):
        check_depth_units(np.zeros((4, 5)), ok, source="ep0.png")
    m = ok.to_metres(np.array([[0, 100, 800, 65535]], np.uint16))
    assert m.tolist() == [[0.0, pytest.approx(0.1), pytest.approx(0.8), pytest.approx(65.535)]]


@pytest.mark.parametrize("rotation,make", [
    ("quat_xyzw", lambda r: r.as_quat()),
    ("quat_wxyz", lambda r: r.as_quat()[:, [3, 0, 1, 2]]),
    ("euler", lambda r: r.as_euler("xyz")),
    ("rotvec", lambda r: r.as_rotvec()),
    ("matrix", lambda r: r.as_matrix().reshape(-1, 9)),
])
def test_every_rotation_format_maps_to_the_same_6d(rotation, make):
    rots = Rotation.random(6, random_state=1)
    pos, grip = np.random.default_rng(0).uniform(-1, 1, (6, 3)), np.ones((6, 1))
    layout = ActionLayout(rotation=rotation)
    train = layout.to_training(np.concatenate([pos, make(rots), grip], 1))
    assert train.shape == (6, 10)
    np.testing.assert_allclose(rot6d_to_matrix(torch.tensor(train[:, 3:9])).numpy(),
                               rots.as_matrix(), atol=1e-5)
    back = layout.from_training(train)
    np.testing.assert_allclose(layout.to_training(back), train, atol=1e-5)
    with pytest.raises(ValueError, match="have 5 columns.*needs"):
        layout.to_training(np.zeros((2, 5)))


def test_stats_normalise_round_trip_and_travel_in_the_state_dict():
    a = np.random.default_rng(0).normal([0.4, 0, 0.3, 0, 0, 0, 0, 0, 0, 0.04],
                                        [0.1, 0.2, 0.05, 1, 1, 1, 1, 1, 1, 0.02], (100, 10))
    stats = ActionStats.fit(a, identity_dims=range(3, 9))
    t = torch.tensor(a, dtype=torch.float32)
    n = stats.normalize(t)
    assert torch.allclose(n[:, 3:9], t[:, 3:9])  # rotation columns untouched
    assert torch.allclose(n[:, [0, 1, 2, 9]].std(0), torch.ones(4), atol=0.02)
    assert torch.allclose(stats.denormalize(n), t, atol=1e-5)
    assert ActionStats.from_dict(json.loads(json.dumps(stats.to_dict()))) == stats
    policy = attach_action_stats(torch.nn.Linear(2, 10), stats)
    off, sc = action_stats_from_state_dict(policy.state_dict())
    assert torch.allclose(n * sc + off, t, atol=1e-5)
    with pytest.raises(ValueError, match="NaN/inf in dimensions \\[2\\]"):
        ActionStats.fit(np.where(np.arange(10) == 2, np.nan, a))


def test_rotation_loss_and_physical_errors():
    layout = ActionLayout(rotation="quat_xyzw")
    target = layout.to_training(np.array([[0.5, 0, 0.2, 0, 0, 0, 1, 1.0]]))
    turned = Rotation.from_euler("z", 10, degrees=True).as_quat()
    pred = layout.to_training(np.array([[0.503, 0.004, 0.2, *turned, 0.5]]))
    errs = action_errors(torch.tensor(pred), torch.tensor(target), layout)
    assert errs["pos_mm"] == pytest.approx(5.0, abs=1e-3)
    assert errs["rot_deg"] == pytest.approx(10.0, abs=1e-3)
    assert errs["gripper"] == pytest.approx(0.5)
    loss = rotation_loss(torch.tensor(pred[:, 3:9]), torch.tensor(target[:, 3:9]))
    assert float(loss) == pytest.approx(8 * np.sin(np.deg2rad(5)) ** 2, rel=1e-4)
