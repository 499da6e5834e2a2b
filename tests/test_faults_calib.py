"""Hostile inputs to calibrations, recorded rotations and deployment: each is refused or
warned about in words that name the file, camera, episode or option and the fix.

The calibration cases run through both readers (a dataset's calibration file,
:mod:`lift3d_rl.data.calibration`, and a deployment camera, :mod:`lift3d_rl.deploy.calibration`),
which share their checks.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from real_scene import camera, look_at, render, two_cameras

from lift3d_rl.data.calibration import Calibration, CalibrationError, load_calibration
from lift3d_rl.data.calibration_checks import cross_camera_warnings
from lift3d_rl.deploy.calibration import Calibration as DeployCalibration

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
    cal = load_calibration(_write(tmp_path, _cam_yaml()))
    assert cal["front"].fov_deg()[0] == pytest.approx(55.8, abs=0.1)
    assert DeployCalibration.from_dict(_deploy_entry()).fx == 605.1


def test_intrinsics_of_another_image_size_name_the_principal_point(tmp_path):
    # the 640x480 intrinsics written for frames stored at 320x240
    path = _write(tmp_path, _cam_yaml(h=240, w=320))
    with pytest.raises(CalibrationError, match=r"cal.yaml: camera 'front': principal point "
                       r"cx=321.2 lies outside the image \(320 pixels wide.*another image size"
                       r".*about 643x482"):
        load_calibration(path)
    with pytest.raises(CalibrationError, match=r"cy=240.7 lies outside the image \(240 pixels"):
        DeployCalibration.from_dict(_deploy_entry(width=320, height=240))


def test_a_focal_length_ten_times_too_large_names_the_field_of_view(tmp_path):
    path = _write(tmp_path, _cam_yaml(fx=6051.0))
    with pytest.raises(CalibrationError, match=r"cal.yaml: camera 'front': fx=6051 pixels gives "
                       r"a horizontal field of view of 6.1 degrees over 640 pixels.*10 to 170; "
                       r"60 degrees would be fx = 554"):
        load_calibration(path)
    with pytest.raises(CalibrationError, match=r"fy=6048 pixels gives a vertical field of "
                       r"view of 4.5 degrees over 480 pixels"):
        DeployCalibration.from_dict(_deploy_entry(fy=6048.0))
    with pytest.raises(CalibrationError, match=r"fx=6.051 pixels gives a horizontal field of "
                       r"view of 177.8 degrees"):
        DeployCalibration.from_dict(_deploy_entry(fx=6.051))


def test_two_cameras_reading_one_depth_key_are_refused(tmp_path):
    text = _cam_yaml() + _cam_yaml().split("cameras:\n")[1].replace("front:", "side:")
    with pytest.raises(CalibrationError, match=r"cal.yaml: cameras \['front', 'side'\] all read "
                       r"depth from key 'observation.images.depth'"):
        load_calibration(_write(tmp_path, text))


def test_one_camera_name_twice_is_refused_in_yaml_json_and_code(tmp_path):
    text = _cam_yaml() + _cam_yaml().split("cameras:\n")[1].replace("depth\n", "depth2\n")
    with pytest.raises(CalibrationError, match=r"cal.yaml line 14: 'front' appears twice"):
        load_calibration(_write(tmp_path, text))
    entry = json.dumps({"image_size": [480, 640], "depth_scale": 0.001,
                        "intrinsics": {"fx": 605, "fy": 605, "cx": 320, "cy": 240}})
    path = _write(tmp_path, f'{{"cameras": {{"front": {entry}, "front": {entry}}}}}', "cal.json")
    with pytest.raises(CalibrationError, match=r"cal.json names 'front' twice"):
        load_calibration(path)
    one = load_calibration(_write(tmp_path, _cam_yaml()))["front"]
    with pytest.raises(CalibrationError, match=r"cameras \['front'\] are listed more than once"):
        Calibration((one, one))
    (tmp_path / "cam.yaml").write_text("fx: 605\nfx: 600\n")
    with pytest.raises(ValueError, match="'fx' appears twice"):
        DeployCalibration.load(tmp_path / "cam.yaml")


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
        load_calibration(path)
    deploy_message = message.replace(
        "K must be a 3x3 matrix \\(a list of rows\\)",
        "intrinsics \\(K\\) must be a finite \\(3, 3\\) matrix").replace("K's last row",
                                                                         "the last row")
    with pytest.raises(ValueError, match=deploy_message):
        DeployCalibration.from_dict(entry)


def test_an_inverted_camera_to_world_is_warned_about_with_its_fix():
    box_low, box_high = [-0.3, -0.3, 0.0], [0.3, 0.3, 0.3]
    # a camera in front of and above the table, looking down at it at 45 degrees
    good = camera("front", (0.0, -0.8, 0.8))
    assert Calibration((good,)).scene_warnings(box_low=box_low, box_high=box_high) == []
    inverted = camera("front", (0.0, -0.8, 0.8))
    object.__setattr__(inverted, "camera_to_world", np.linalg.inv(look_at((0.0, -0.8, 0.8))))
    (doubt,) = Calibration((inverted,), source="cal.yaml").scene_warnings(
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
    shifted = Calibration((left, camera("right", moved[:3, 3])), source="cal.yaml")
    object.__setattr__(shifted.cameras[1], "camera_to_world", moved)
    (doubt,) = shifted.scene_warnings(depth)
    assert doubt.startswith("cal.yaml: the cameras disagree on where the table is")
    assert "left z=0.005 m" in doubt and "right z=0.305 m" in doubt
    assert "the camera_to_world of 'left' or 'right' is likely wrong" in doubt
    assert cross_camera_warnings({"a": np.zeros((10, 3))}) == []  # too few points: no guess


def test_the_importer_warns_about_an_inverted_pose(tmp_path):
    from test_data_import_real import _episodes, _settings

    from lift3d_rl.data.real import import_episodes

    eye = (0.0, -0.8, 0.8)
    cal = Calibration((camera("front", eye, depth_scale=1.0),))  # depth in metres
    eps = _episodes(cal, (2, 2))
    object.__setattr__(cal.cameras[0], "camera_to_world", np.linalg.inv(look_at(eye)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(ValueError, match="no valid point"):  # it sees nothing in the box
            import_episodes(eps, tmp_path / "out", _settings(), calibration=cal, source={})
    assert any("probably world-to-camera; invert it" in str(w.message) for w in caught)


def test_lerobot_features_given_as_a_list_name_the_file(tmp_path):
    from lift3d_rl.data.frames_lerobot import LeRobotLayout
    from lift3d_rl.data.storage import DatasetError

    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(json.dumps(
        {"codebase_version": "v2.1", "fps": 10, "features": ["observation.images.depth"]}))
    with pytest.raises(DatasetError, match=r"meta/info.json: 'features' must map each feature "
                                           r"name to its description.*got a list"):
        LeRobotLayout(tmp_path)
