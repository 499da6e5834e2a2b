"""Hostile inputs to calibrations, recorded rotations and deployment: each is refused or
warned about in words that name the file, camera, episode or option and the fix.

The calibration cases run through both entry points of the one reader (a dataset's
calibration file, :class:`~lift3d_rl.cameras.CameraRig`, and a deployment camera,
:class:`~lift3d_rl.cameras.CameraCalibration`), which share their checks.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from real_scene import camera, look_at, render, two_cameras
from scipy.spatial.transform import Rotation

from lift3d_rl.cameras import CalibrationError, CameraCalibration, CameraRig
from lift3d_rl.cameras.checks import cross_camera_warnings

# a RealSense-like 640x480 camera 1 m above the table, looking down at the origin
CAM_YAML = """\
version: 1
frame: world
cameras:
  front:
    key: observation.images.depth
    image_size: [{h}, {w}]
    intrinsics: {{fx: {fx}, fy: 604.8, cx: {cx}, cy: 240.7}}
    camera_to_world:
      - [1, 0, 0, 0.0]
      - [0, -1, 0, 0.0]
      - [0, 0, -1, 1.0]
      - [0, 0, 0, 1]
    depth_scale: 0.001
"""


def _write(tmp_path, text, name="cal.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _cam_yaml(h=480, w=640, fx=605.1, cx=321.2):
    return CAM_YAML.format(h=h, w=w, fx=fx, cx=cx)


def _deploy_entry(**change):
    entry = {"width": 640, "height": 480, "fx": 605.1, "fy": 604.8, "cx": 321.2, "cy": 240.7,
             "camera_to_world": np.diag([1.0, -1, -1, 1]).tolist(), "depth_scale": 0.001}
    entry.update(change)
    return entry


def test_a_plausible_calibration_loads_in_both_readers(tmp_path):
    cal = CameraRig.load(_write(tmp_path, _cam_yaml()))
    assert cal["front"].fov_deg()[0] == pytest.approx(55.8, abs=0.1)
    assert CameraCalibration.from_dict(_deploy_entry()).fx == 605.1


def test_intrinsics_of_another_image_size_name_the_principal_point(tmp_path):
    # the 640x480 intrinsics written for frames stored at 320x240
    path = _write(tmp_path, _cam_yaml(h=240, w=320))
    with pytest.raises(CalibrationError, match=r"cal.yaml: camera 'front': principal point "
                       r"cx=321.2 lies outside the image \(320 pixels wide.*another image size"
                       r".*about 643x482"):
        CameraRig.load(path)
    with pytest.raises(CalibrationError, match=r"cy=240.7 lies outside the image \(240 pixels"):
        CameraCalibration.from_dict(_deploy_entry(width=320, height=240))


def test_a_focal_length_ten_times_too_large_names_the_field_of_view(tmp_path):
    path = _write(tmp_path, _cam_yaml(fx=6051.0))
    with pytest.raises(CalibrationError, match=r"cal.yaml: camera 'front': fx=6051 pixels gives "
                       r"a horizontal field of view of 6.1 degrees over 640 pixels.*10 to 170; "
                       r"60 degrees would be fx = 554"):
        CameraRig.load(path)
    with pytest.raises(CalibrationError, match=r"fy=6048 pixels gives a vertical field of "
                       r"view of 4.5 degrees over 480 pixels"):
        CameraCalibration.from_dict(_deploy_entry(fy=6048.0))
    with pytest.raises(CalibrationError, match=r"fx=6.051 pixels gives a horizontal field of "
                       r"view of 177.8 degrees"):
        CameraCalibration.from_dict(_deploy_entry(fx=6.051))


def test_two_cameras_reading_one_depth_key_are_refused(tmp_path):
    text = _cam_yaml() + _cam_yaml().split("cameras:\n")[1].replace("front:", "side:")
    with pytest.raises(CalibrationError, match=r"cal.yaml: cameras \['front', 'side'\] all read "
                       r"depth from key 'observation.images.depth'"):
        CameraRig.load(_write(tmp_path, text))


def test_one_camera_name_twice_is_refused_in_yaml_json_and_code(tmp_path):
    text = _cam_yaml() + _cam_yaml().split("cameras:\n")[1].replace("depth\n", "depth2\n")
    with pytest.raises(CalibrationError, match=r"cal.yaml line 14: 'front' appears twice"):
        CameraRig.load(_write(tmp_path, text))
    entry = json.dumps({"image_size": [480, 640], "depth_scale": 0.001,
                        "intrinsics": {"fx": 605, "fy": 605, "cx": 320, "cy": 240}})
    path = _write(tmp_path, f'{{"cameras": {{"front": {entry}, "front": {entry}}}}}', "cal.json")
    with pytest.raises(CalibrationError, match=r"cal.json names 'front' twice"):
        CameraRig.load(path)
    one = CameraRig.load(_write(tmp_path, _cam_yaml()))["front"]
    with pytest.raises(CalibrationError, match=r"cameras \['front'\] are listed more than once"):
        CameraRig((one, one))
    (tmp_path / "cam.yaml").write_text("fx: 605\nfx: 600\n")
    with pytest.raises(ValueError, match="'fx' appears twice"):
        CameraCalibration.load(tmp_path / "cam.yaml")


@pytest.mark.parametrize("field, value, message", [
    ("K", [[605, 0], [0, 605]], r"K must be a 3x3 matrix \(a list of rows\); got shape \(2, 2\)"),
    ("K", [[605, 0, 0], [0, 605, 0], [321, 240, 1]], r"K's last row must be \[0, 0, 1\].*"
                                                      r"transposed"),
    ("fx", "fifty-six", r"intrinsics.fx must be a number; got 'fifty-six'"),
    ("camera_to_world", np.diag([1.0, 1, -1, 1]).tolist(), r"determinant -1.000: a reflection"),
    ("camera_to_world", np.diag([2.0, 1, 1, 1]).tolist(), r"not orthonormal"),
    ("image_size", [480.5, 640], r"image_size must be two positive integers"),
])
def test_malformed_fields_are_named_in_both_readers(tmp_path, field, value, message):
    data = {"cameras": {"front": {
        "image_size": [480, 640], "depth_scale": 0.001,
        "intrinsics": {"fx": 605.1, "fy": 604.8, "cx": 321.2, "cy": 240.7},
        "camera_to_world": np.eye(4).tolist()}}}
    entry = data["cameras"]["front"]
    if field == "K":
        entry.pop("intrinsics")
    if field == "fx":
        entry["intrinsics"]["fx"] = value
    else:
        entry[field] = value
    path = _write(tmp_path, json.dumps(data), "cal.json")
    with pytest.raises(CalibrationError, match=rf"cal.json: camera 'front'.*{message}"):
        CameraRig.load(path)
    with pytest.raises(ValueError, match=message):  # one parser: the same words
        CameraCalibration.from_dict(entry)


def test_an_inverted_camera_to_world_is_warned_about_with_its_fix():
    box_low, box_high = [-0.3, -0.3, 0.0], [0.3, 0.3, 0.3]
    # a camera in front of and above the table, looking down at it at 45 degrees
    good = camera("front", (0.0, -0.8, 0.8))
    assert CameraRig((good,)).scene_warnings(box_low=box_low, box_high=box_high) == []
    inverted = camera("front", (0.0, -0.8, 0.8))
    object.__setattr__(inverted, "camera_to_world", np.linalg.inv(look_at((0.0, -0.8, 0.8))))
    (doubt,) = CameraRig((inverted,), source="cal.yaml").scene_warnings(
        box_low=box_low, box_high=box_high)
    assert doubt.startswith("cal.yaml: camera 'front': the crop box centre [0.0, 0.0, 0.15] is ")
    assert "degrees off the optical axis" in doubt
    assert "its inverse would place the camera at [0.0, -0.8, 0.8] looking at the box" in doubt
    assert doubt.endswith("camera_to_world is probably world-to-camera; invert it")


def test_cameras_disagreeing_on_the_table_height_are_warned_about():
    cal = two_cameras()
    depth = [c.to_metres(np.round(render(c) / c.depth_scale)) for c in cal.cameras]
    assert cal.scene_warnings(depth) == []
    left, right = cal.cameras
    moved = right.camera_to_world.copy()
    moved[2, 3] += 0.3  # the right camera's height measured from another origin
    shifted = CameraRig((left, camera("right", moved[:3, 3])), source="cal.yaml")
    object.__setattr__(shifted.cameras[1], "camera_to_world", moved)
    (doubt,) = shifted.scene_warnings(depth)
    assert doubt.startswith("cal.yaml: the cameras disagree on where the table is")
    assert "left z=0.005 m" in doubt and "right z=0.305 m" in doubt
    assert "the camera_to_world of 'left' or 'right' is likely wrong" in doubt
    assert cross_camera_warnings({"a": np.zeros((10, 3))}) == []  # too few points: no guess


def test_the_importer_warns_about_an_inverted_pose(tmp_path):
    from test_data_import_real import _episodes, _settings

    from lift3d_rl.data.recordings import import_episodes

    eye = (0.0, -0.8, 0.8)
    cal = CameraRig((camera("front", eye, depth_scale=1.0),))  # depth in metres
    eps = _episodes(cal, (2, 2))
    object.__setattr__(cal.cameras[0], "camera_to_world", np.linalg.inv(look_at(eye)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(ValueError, match="has no point inside the crop box"):  # sees nothing
            import_episodes(eps, tmp_path / "out", _settings(), calibration=cal, source={})
    assert any("probably world-to-camera; invert it" in str(w.message) for w in caught)


def test_lerobot_features_given_as_a_list_name_the_file(tmp_path):
    from lift3d_rl.data.lerobot.reader import LeRobotLayout
    from lift3d_rl.data.storage import DatasetError

    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(json.dumps(
        {"codebase_version": "v2.1", "fps": 10, "features": ["observation.images.depth"]}))
    with pytest.raises(DatasetError, match=r"meta/info.json: 'features' must map each feature "
                                           r"name to its description.*got a list"):
        LeRobotLayout(tmp_path)


# -- recorded rotations ---------------------------------------------------------------


def _actions(rot: np.ndarray) -> np.ndarray:
    """``(T, 3 + w + 1)`` actions: position, the given rotation columns, gripper."""
    n = len(rot)
    return np.concatenate([np.full((n, 3), 0.4), rot, np.zeros((n, 1))], 1)


def _quat(n=4):
    return Rotation.random(n, random_state=0).as_quat()


@pytest.mark.parametrize("norm", [0.0, 1e-12])
def test_zero_and_near_zero_quaternions_are_refused_naming_the_frames(norm):
    from lift3d_rl.data.recordings.actions import ActionLayout

    q = _quat()
    q[2] = [0.0, 0.0, 0.0, norm]  # normalised, 1e-12 would become a 180 degree turn
    layout = ActionLayout(rotation="quat_xyzw")
    for call in (lambda: layout.check(_actions(q), source="episode 3 (rec)"),
                 lambda: layout.to_training(_actions(q), source="episode 3 (rec)")):
        with pytest.raises(ValueError, match=rf"episode 3 \(rec\): quaternions of norm "
                                             rf"{norm:.3g} at frames \[2\].*no rotation"):
            call()


def test_quaternions_far_from_unit_norm_are_warned_about():
    from lift3d_rl.data.recordings.actions import ActionLayout

    q = _quat()
    layout = ActionLayout(rotation="quat_wxyz")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        layout.check(_actions(q * 1.001), source="episode 0 (rec)")  # rounding: quiet
    q[1] *= 3
    with pytest.warns(UserWarning, match=r"episode 0 \(rec\): quaternions of norm 3 to 3 at "
                                         r"frames \[1\], not 1"):
        layout.check(_actions(q), source="episode 0 (rec)")


@pytest.mark.parametrize("rotation", ["euler", "rotvec"])
def test_angles_in_degrees_without_the_option_are_warned_about(rotation):
    from lift3d_rl.data.recordings.actions import ActionLayout

    deg = Rotation.random(4, random_state=1).as_euler("xyz", degrees=True)
    deg[0] = [10.0, 170.0, -90.0]
    if rotation == "rotvec":
        deg = Rotation.from_euler("xyz", deg, degrees=True).as_rotvec(degrees=True)
    with pytest.warns(UserWarning, match=r"episode 1 \(rec\): (Euler angles|rotation vectors) "
                                         r"up to .* beyond 2 pi radians: degrees\? pass "
                                         r"--degrees"):
        ActionLayout(rotation=rotation).check(_actions(deg), source="episode 1 (rec)")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ActionLayout(rotation=rotation, degrees=True).check(_actions(deg), source="e")
        ActionLayout(rotation=rotation).check(_actions(np.radians(deg)), source="e")


@pytest.mark.parametrize("bad", ["zeros", "parallel"])
def test_degenerate_6d_rotations_are_refused(bad):
    from lift3d_rl.data.recordings.actions import ActionLayout, matrix_to_rot6d

    r6 = matrix_to_rot6d(Rotation.random(3, random_state=2).as_matrix())
    r6[1] = 0.0 if bad == "zeros" else np.r_[r6[1, :3], 2 * r6[1, :3]]
    with pytest.raises(ValueError, match=r"episode 2 \(rec\): 6-D rotations with a zero column "
                                         r"or parallel columns at frames \[1\]"):
        ActionLayout(rotation="rot6d").check(_actions(r6), source="episode 2 (rec)")


def test_a_reflection_given_as_a_rotation_matrix_is_refused():
    from lift3d_rl.data.recordings.actions import ActionLayout

    m = Rotation.random(3, random_state=3).as_matrix()
    m[2, :, 0] *= -1
    with pytest.raises(ValueError, match=r"rotation matrices that are not rotations at frames "
                                         r"\[2\] \(determinant -1"):
        ActionLayout(rotation="matrix").to_training(_actions(m.reshape(3, 9)))


@pytest.mark.parametrize("order", ["xxy", "abc", "xyzx", "xYz"])
def test_a_bad_euler_order_lists_the_valid_ones(order):
    from lift3d_rl.data.recordings.actions import ActionLayout

    with pytest.raises(ValueError, match=rf"unknown Euler axis sequence '{order}' "
                                         r"\(--euler-order\); expected one of \['xyx', 'xyz'"
                                         r".*'ZYZ'\]"):
        ActionLayout(rotation="euler", euler_order=order)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("inf")])
def test_a_zero_or_negative_position_scale_is_refused(scale):
    from lift3d_rl.data.recordings.actions import ActionLayout

    with pytest.raises(ValueError, match=r"position_scale \(--position-scale\) must be a "
                                         r"positive number"):
        ActionLayout(rotation="quat_xyzw", position_scale=scale)


def test_the_importer_names_the_episode_of_a_zero_quaternion(tmp_path):
    from test_data_import_real import _episodes, _settings

    from lift3d_rl.data.recordings import RecordingError, import_episodes

    cal = CameraRig((camera("front", (0.0, 0.0, 1.0), depth_scale=1.0),))
    eps = _episodes(cal, (2, 3))
    eps[1].action[2, 3:7] = 0.0
    with pytest.raises(RecordingError, match=r"episode 1 \(mem\): quaternions of norm 0 at "
                                             r"frames \[2\]"):
        import_episodes(eps, tmp_path / "out", _settings(), calibration=cal, source={})
    assert not (tmp_path / "out").exists()


# -- deployment inputs ----------------------------------------------------------------


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    """A tiny random-init MetaWorld PointNet run and its loaded policy."""
    pytest.importorskip("metaworld")
    from deploy_helpers import write_checkpoint

    from lift3d_rl.deploy import load_policy

    run = write_checkpoint("pointnet", tmp_path_factory.mktemp("faults_calib") / "run")
    return run, load_policy(run, torch_threads=1)


@pytest.fixture(scope="module")
def fused_run(tmp_path_factory):
    """A two-camera offline run (the deploy_offline tests' recording, trained 2 epochs)."""
    from test_deploy_offline import _train

    from lift3d_rl.deploy import load_policy

    _, run, eps = _train(tmp_path_factory.mktemp("faults_calib_fused"), two_cameras(), "fused")
    return load_policy(run), eps


def _sim_obs(policy, depth):
    return {"depth": depth, "robot_state": np.zeros(policy.specs.robot_state_shape, np.float32)}


@pytest.mark.mujoco
def test_depth_with_a_trailing_channel_axis_says_how_to_pass_it(sim_run):
    from lift3d_rl.deploy import ObservationError

    _, policy = sim_run
    h, w = policy.image_size
    depth = np.full((h, w), 1.0, np.float32)
    policy.act(_sim_obs(policy, depth))  # (H, W) acts
    policy.reset()
    with pytest.raises(ObservationError, match=rf"'depth' has shape \({h}, {w}, 1\): a trailing "
                                               r"channel axis .*pass depth\[\.\.\., 0\]"):
        policy.act(_sim_obs(policy, depth[..., None]))
    batch = {"depth": np.stack([depth, depth])[..., None],
             "robot_state": np.zeros((2, *policy.specs.robot_state_shape), np.float32)}
    with pytest.raises(ObservationError, match=r"image \(B, H, W, 1\).*depth is \(B, H, W\)"):
        policy.act(batch)


@pytest.mark.mujoco
def test_a_list_of_frames_of_two_sizes_names_the_sizes(sim_run):
    from lift3d_rl.deploy import ObservationError

    _, policy = sim_run
    h, w = policy.image_size
    frames = [np.ones((h, w), np.float32), np.ones((h // 2, w // 2), np.float32)]
    with pytest.raises(ObservationError, match=rf"'depth' is a list of 2 arrays of shapes "
                                               rf"\[\({h}, {w}\), \({h // 2}, {w // 2}\)\]"):
        policy.act(_sim_obs(policy, frames))


def test_a_fused_run_given_a_list_or_channel_axis_names_the_cameras(fused_run):
    from lift3d_rl.deploy import ObservationError

    policy, eps = fused_run
    left, right = (eps[0].depth[n][0] for n in ("left", "right"))
    state = np.zeros(2, np.float32)
    policy.act({"depth": {"left": left, "right": right}, "robot_state": state})
    with pytest.raises(ObservationError, match=r"fuses the cameras \['left', 'right'\] \(left "
                                               r"48x64, right 48x64, H x W\).*got a list of 2 "
                                               r"arrays of shapes \[\(48, 64\), \(24, 32\)\]"):
        policy.act({"depth": [left, right[::2, ::2]], "robot_state": state})
    with pytest.raises(ObservationError, match=r"depth of camera 'right' has shape "
                                               r"\(48, 64, 1\): a trailing channel axis"):
        policy.act({"depth": {"left": left, "right": right[..., None]}, "robot_state": state})


def test_a_pickled_module_or_bare_state_dict_is_not_our_checkpoint(tmp_path):
    import torch

    from lift3d_rl.deploy import load_policy
    from lift3d_rl.weights import CheckpointMismatchError

    torch.save(torch.nn.Linear(3, 2), tmp_path / "linear.pt")
    with pytest.raises(CheckpointMismatchError, match=r"linear.pt is not a lift3d_rl checkpoint: "
                       r"it holds a pickled Python object \(torch.nn.modules.linear.Linear\).*"
                       r"Pass a lift3d_rl run directory or its checkpoints/best.pt"):
        load_policy(tmp_path / "linear.pt")
    torch.save(torch.nn.Linear(3, 2).state_dict(), tmp_path / "state.pt")
    with pytest.raises(CheckpointMismatchError, match=r"state.pt is not a lift3d_rl checkpoint: "
                       r"it holds a bare state dict of 2 tensors \(bias, weight\).*"
                       r"policy.encoder.checkpoint=<file>"):
        load_policy(tmp_path / "state.pt")


def _stage1_run(root):
    """A stage-1 (MAE) run's checkpoints: best.pt with its PretrainConfig, and encoder.pt."""
    import dataclasses

    import torch

    from lift3d_rl.config import PretrainConfig
    from lift3d_rl.weights import FORMAT_VERSION, write_checkpoint

    (root / "checkpoints").mkdir(parents=True)
    state = {"w": torch.zeros(2)}
    write_checkpoint({"format_version": FORMAT_VERSION, "model": state,
                      "config": dataclasses.asdict(PretrainConfig()),
                      "counters": {"epoch": 1, "step": 1}}, root / "checkpoints" / "best.pt")
    write_checkpoint({"format_version": FORMAT_VERSION, "model": state,
                      "meta": {"format": "lift3d_rl.mae_encoder"}},
                     root / "checkpoints" / "encoder.pt")
    return root


@pytest.mark.parametrize("given", ["encoder.pt", "best.pt", "run_dir"])
def test_a_stage1_checkpoint_or_run_given_to_deploy_says_what_to_pass(tmp_path, given):
    from lift3d_rl.deploy import load_policy
    from lift3d_rl.weights import CheckpointMismatchError

    run = _stage1_run(tmp_path / "mae")
    path = run if given == "run_dir" else run / "checkpoints" / given
    encoder = run / "checkpoints" / "encoder.pt"
    with pytest.raises(CheckpointMismatchError, match=r"is a stage-1 \(MAE pretraining\) "
                       r"checkpoint, not a stage-2 policy: it cannot be deployed\. Use its "
                       rf"encoder in a BC run: policy.encoder.checkpoint={encoder}, then deploy "
                       r"that BC run"):
        load_policy(path)


def test_a_lift3d_file_without_a_policy_is_named(tmp_path):
    import torch

    from lift3d_rl.deploy import load_policy
    from lift3d_rl.weights import FORMAT_VERSION, CheckpointMismatchError, write_checkpoint

    write_checkpoint({"format_version": FORMAT_VERSION, "model": {"w": torch.zeros(1)}},
                     tmp_path / "weights.pt")
    with pytest.raises(CheckpointMismatchError, match=r"weights.pt is a lift3d_rl file but no "
                                                      r"policy checkpoint: it lacks \['config'\]"):
        load_policy(tmp_path / "weights.pt")


@pytest.mark.mujoco
def test_an_inverted_deployment_calibration_is_warned_about_even_when_accepted(sim_run):
    _, policy = sim_run
    cal = CameraCalibration.from_pinhole(policy.run_camera)
    depth = np.full(policy.image_size, 1.0, np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the run's own camera looks at its crop box
        policy.session().act(_sim_obs(policy, depth), calibration=cal)
    inverted = cal.replace(camera_to_world=tuple(map(tuple, np.linalg.inv(cal.pose))))
    with pytest.warns(UserWarning, match=r"calibration: the crop box centre .* degrees off the "
                                         r"optical axis.*probably world-to-camera; invert it"):
        try:
            policy.session().act(_sim_obs(policy, depth), calibration=inverted,
                                 accept_calibration=True)
        except ValueError:  # it sees nothing inside the crop box: also refused
            pass


def test_a_translation_in_millimetres_is_warned_about_with_or_without_a_crop_box():
    mm = camera("front", (0.0, -800.0, 800.0))
    (with_box,) = CameraRig((mm,)).scene_warnings(box_low=[-0.3, -0.3, 0.0],
                                                    box_high=[0.3, 0.3, 0.3])
    assert "is 1131.3 m from the crop box centre: a translation in millimetres?" in with_box
    (without,) = CameraRig((mm,)).scene_warnings()
    assert "1131.4 m from the world origin (robot base): a translation in millimetres?" in without
    assert CameraRig((camera("front", (0.0, -0.8, 0.8)),)).scene_warnings() == []
