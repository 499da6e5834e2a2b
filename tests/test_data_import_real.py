"""Real recordings in: LeRobot v2.1/v3.0 with depth images and depth video, DP3 zarr v2/v3,
calibrated and fused clouds, bad inputs (datasets written here, a ray-cast scene)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from real_scene import BOX_HIGH, on_box_face, one_camera, render, two_cameras
from scipy.spatial.transform import Rotation

from lift3d_rl import keys
from lift3d_rl.cameras import CalibrationError, CameraRig
from lift3d_rl.data.lerobot.depth import quantize_depth
from lift3d_rl.data.lerobot.recordings import import_lerobot
from lift3d_rl.data.lerobot.writer import write_lerobot
from lift3d_rl.data.recordings import (
    CloudBuilder,
    ImportSettings,
    RecordedEpisode,
    RecordingError,
    load_real_dataset,
)
from lift3d_rl.data.recordings.actions import ActionLayout
from lift3d_rl.data.recordings.dp3_zarr import import_zarr
from lift3d_rl.data.storage import DatasetCorruptedError, DatasetError

pytest.importorskip("pyarrow")
zarr = pytest.importorskip("zarr")

LENGTHS = (5, 7, 6)
QUAT = ActionLayout(rotation="quat_xyzw")


def _episodes(cal: CameraRig, lengths=LENGTHS, *, rgb: bool = False) -> list[RecordedEpisode]:
    """Episodes whose box slides along x; 7-DoF quaternion actions + gripper, 7-D state."""
    rng = np.random.default_rng(0)
    out = []
    for e, n in enumerate(lengths):
        depth = {c.name: np.stack([render(c, (0.01 * t, 0.0)) for t in range(n)])
                 for c in cal.cameras}
        colour = ({c.name: rng.integers(0, 255, (n, c.height, c.width, 3), dtype=np.uint8)
                   for c in cal.cameras} if rgb else {})
        act = np.concatenate([rng.uniform(-0.5, 0.5, (n, 3)),
                              Rotation.random(n, random_state=e).as_quat(),
                              rng.uniform(0, 0.08, (n, 1))], 1)
        out.append(RecordedEpisode(index=e, source="mem", action=act, depth=depth, rgb=colour,
                                   state=rng.normal(size=(n, 7)).astype(np.float32),
                                   task="push the box"))
    return out


def _settings(**kw) -> ImportSettings:
    base = dict(num_points=64, actions=QUAT, val_episodes=1, crop_low=[-0.5, -0.5, 0.01],
                crop_high=[0.5, 0.5, 0.5])
    return ImportSettings(**{**base, **kw})


@pytest.mark.parametrize("version", ["v2.1", "v3.0"])
@pytest.mark.parametrize("depth_format", ["png", "tiff", "video"])
def test_lerobot_layouts_import_world_frame_clouds(tmp_path, version, depth_format):
    cal = one_camera()
    eps = _episodes(cal, rgb=depth_format != "tiff")
    src = write_lerobot(tmp_path / "src", eps, cal, version=version, depth_format=depth_format)
    out = import_lerobot(src, tmp_path / "out", _settings(store_depth=True, store_pixels=True))
    ds = load_real_dataset(out)
    assert ds.meta["source"]["lerobot_version"] == version and ds.meta["frame"] == "world"
    assert ds.meta["splits"]["train"]["episodes"] == 2 and ds.val.batch_size[0] > 0
    steps = torch.cat([ds.train, ds.val])
    assert steps.batch_size[0] == sum(LENGTHS)
    assert steps.get(keys.POINT_CLOUD).shape[1:] == (64, 3)
    assert steps.get(keys.ROBOT_STATE).shape[1:] == (7,)
    # every point lies on the box top (z = 0.2) or its sides: the crop removed the table,
    # and the millimetre quantisation moves points by at most ~0.6 mm
    pts = steps.get(keys.POINT_CLOUD).reshape(-1, 3).numpy()
    assert np.isfinite(pts).all()
    top = np.abs(pts[:, 2] - BOX_HIGH[2]) < 1e-3
    assert top.mean() > 0.5
    for e, n in enumerate(LENGTHS):  # the box moves with the recording (frames in order)
        ep = steps[steps.get(keys.EPISODE).flatten() == e]
        order = ep.get(keys.STEP).flatten().argsort()
        x_mean = [float(c[np.abs(c[:, 2] - 0.2) < 1e-3, 0].mean())
                  for c in ep.get(keys.POINT_CLOUD)[order].numpy()]
        np.testing.assert_allclose(x_mean, 0.01 * np.arange(n), atol=0.008)
        # actions: the recorded 7-DoF columns come back from the 10-D training form
        rec = QUAT.from_training(ep.get(keys.ACTION)[order])
        q_ok = np.minimum(np.abs(rec[:, 3:7] - eps[e].action[:, 3:7]).max(1),
                          np.abs(rec[:, 3:7] + eps[e].action[:, 3:7]).max(1))
        assert q_ok.max() < 1e-4 and np.abs(rec[:, [0, 1, 2, 7]]
                                            - eps[e].action[:, [0, 1, 2, 7]]).max() < 1e-5
    assert steps.get(keys.DEPTH).shape[1:] == (48, 64)
    if depth_format != "tiff":
        assert keys.PIXELS in steps.keys()
    stats = ds.stats
    assert stats.normalization == "zscore" and stats.dim == 10
    n = stats.normalize(ds.train.get(keys.ACTION))
    assert torch.allclose(n[:, [0, 1, 2, 9]].mean(0), torch.zeros(4), atol=1e-4)


def test_stored_depth_round_trips_through_uint16(tmp_path):
    cal = one_camera()
    eps = _episodes(cal, (4,))
    src = write_lerobot(tmp_path / "src", eps, cal, depth_format="png")
    out = import_lerobot(src, tmp_path / "out", _settings(val_episodes=0, store_depth=True))
    d = load_real_dataset(out).train.get(keys.DEPTH).numpy()
    np.testing.assert_allclose(d, eps[0].depth["front"], atol=0.5e-3 + 1e-6)


def test_camera_frame_option(tmp_path):
    cal = dataclasses.replace(one_camera(), frame="camera")
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3, 3)), cal, depth_format="png")
    out = import_lerobot(src, tmp_path / "out", _settings(crop_low=None, crop_high=None))
    ds = load_real_dataset(out)
    pts = ds.train.get(keys.POINT_CLOUD).reshape(-1, 3).numpy()
    assert ds.meta["frame"] == "camera"
    # the camera looks straight down from 1 m: optical-frame z is the z-depth 0.8 m / 1 m
    assert np.all((np.abs(pts[:, 2] - 0.8) < 1e-3) | (np.abs(pts[:, 2] - 1.0) < 1e-3))
    lo, hi = ds.meta["crop_low"], ds.meta["crop_high"]  # no crop: the clouds' padded bounds
    assert np.all(pts >= np.array(lo)) and np.all(pts <= np.array(hi))


def test_two_cameras_fuse_into_one_cloud_of_the_same_box():
    cal = two_cameras()
    builder = CloudBuilder(cal, 256, crop_low=[-0.5, -0.5, 0.01], crop_high=[0.5, 0.5, 0.5])
    metres = [c.to_metres(quantize_depth(render(c), c.depth_scale)) for c in cal.cameras]
    per_cam = [builder.per_pixel([m if i == j else np.zeros_like(m) for j, m in enumerate(metres)])
               .numpy() for i in range(2)]
    per_cam = [p[np.isfinite(p).all(1)] for p in per_cam]
    tol = 1.5e-3  # millimetre depth quantisation along oblique rays
    # each camera sees its own side face and the shared top face, at the same place
    left, right = per_cam
    assert on_box_face(left, 0, 0.1, tol).sum() > 10
    assert on_box_face(left, 0, -0.1, tol).sum() == 0
    assert on_box_face(right, 0, -0.1, tol).sum() > 10
    assert on_box_face(right, 0, 0.1, tol).sum() == 0
    for p in per_cam:
        top = on_box_face(p, 2, 0.2, tol)
        assert top.sum() > 10
        on_box = top | on_box_face(p, 0, 0.1, tol) | on_box_face(p, 0, -0.1, tol) \
            | on_box_face(p, 1, 0.1, tol) | on_box_face(p, 1, -0.1, tol)
        assert on_box.all()  # nothing floats off the box: the calibrations agree
    fused, count = builder(metres)
    fused = fused.numpy()
    assert count == len(left) + len(right)
    assert on_box_face(fused, 0, 0.1, tol).any() and on_box_face(fused, 0, -0.1, tol).any()


def test_fused_lerobot_import_with_two_camera_calibration(tmp_path):
    cal = two_cameras()
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3, 3)), cal, version="v3.0",
                        depth_format="video")
    out = import_lerobot(src, tmp_path / "out", _settings(num_points=128))
    ds = load_real_dataset(out)
    assert ds.meta["camera"] == "left+right"
    pts = ds.train.get(keys.POINT_CLOUD).reshape(-1, 3).numpy()
    assert on_box_face(pts, 0, 0.1, 2e-3).any() and on_box_face(pts, 0, -0.1, 2e-3).any()



def test_calibration_read_from_intrinsics_and_extrinsics_features(tmp_path):
    """``observation.intrinsics/extrinsics.<cam>`` (the DP3 pull request's names) stand in
    for a calibration file: the same two-camera clouds as with meta/calibration.yaml."""
    cal = two_cameras()
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3, 3)), cal, version="v3.0",
                        depth_format="png", calibration_features=True)
    info = json.loads((src / "meta/info.json").read_text())
    assert info["features"]["observation.intrinsics.left"]["shape"] == [4]
    assert info["features"]["observation.extrinsics.right"]["shape"] == [16]
    settings = _settings(num_points=128, val_episodes=0)
    with_file = load_real_dataset(import_lerobot(src, tmp_path / "a", settings))
    (src / "meta/calibration.yaml").unlink()
    from_features = load_real_dataset(import_lerobot(src, tmp_path / "b", settings))
    assert from_features.meta["frame"] == "world"
    assert from_features.meta["camera"] == "left+right"
    np.testing.assert_allclose(from_features.train.get(keys.POINT_CLOUD).numpy(),
                               with_file.train.get(keys.POINT_CLOUD).numpy(), atol=1e-5)


def test_intrinsics_features_without_extrinsics_and_moving_cameras(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from lift3d_rl.data.lerobot.reader import LeRobotLayout
    from lift3d_rl.data.lerobot.recordings import feature_calibration

    cal = one_camera()
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3, 3)), cal, version="v3.0",
                        calibration_features=True)
    info_path, data = src / "meta/info.json", src / "data/chunk-000/file-000.parquet"
    info = json.loads(info_path.read_text())
    del info["features"]["observation.extrinsics.front"]
    info_path.write_text(json.dumps(info))
    got = feature_calibration(LeRobotLayout(src))
    assert got is not None and got.frame == "camera"  # no pose: clouds in the camera frame
    c, ref = got.cameras[0], cal.cameras[0]
    assert (c.fx, c.fy, c.cx, c.cy) == pytest.approx((ref.fx, ref.fy, ref.cx, ref.cy))
    assert c.key == ref.key and c.depth_scale == 0.001
    table = pq.read_table(data)
    k = table.column("observation.intrinsics.front").to_pylist()
    k[1] = [v + 1.0 for v in k[1]]  # the intrinsics change within the episode
    i = table.schema.get_field_index("observation.intrinsics.front")
    pq.write_table(table.set_column(i, "observation.intrinsics.front",
                                    pa.array(k, table.schema.field(i).type)), data)
    with pytest.raises(CalibrationError, match="observation.intrinsics.front' changes between"):
        feature_calibration(LeRobotLayout(src))

def _write_dp3(path: Path, fmt: int, lengths=LENGTHS, *, channels: int = 6, depth=None,
               state_len_delta: int = 0, img=None):
    """A DP3 buffer: xyz uniform in [-0.3, 0.3] m, rgb (channels 6) 0-255 as DP3 renders."""
    import numcodecs

    g = zarr.open_group(str(path), mode="w", zarr_format=fmt)
    kw = {"compressors": numcodecs.Blosc(cname="zstd", clevel=3, shuffle=1)} if fmt == 2 else {}
    total = sum(lengths)
    rng = np.random.default_rng(1)
    cloud = rng.uniform(-0.3, 0.3, (total, 300, channels)).astype(np.float32)
    if channels > 3:
        cloud[..., 3:] = rng.integers(0, 256, (total, 300, channels - 3))
    g.create_array("data/point_cloud", data=cloud, chunks=(10, 300, channels), **kw)
    if img is not None:
        g.create_array("data/img", data=img, **kw)
    g.create_array("data/state", data=rng.normal(size=(total + state_len_delta, 9))
                   .astype(np.float32), **kw)
    g.create_array("data/action", data=rng.uniform(-1, 1, (total, 4)).astype(np.float32), **kw)
    if depth is not None:
        g.create_array("data/depth", data=depth, **kw)
    g.create_array("meta/episode_ends", data=np.cumsum(lengths).astype(np.int64), **kw)
    return path, cloud


@pytest.mark.parametrize("fmt", [2, 3])
def test_dp3_zarr_buffers_import(tmp_path, fmt):
    src, cloud = _write_dp3(tmp_path / "buf.zarr", fmt)
    out = import_zarr(src, tmp_path / "out", ImportSettings(num_points=64, val_episodes=1),
                      frame="dp3_camera")
    ds = load_real_dataset(out)
    assert ds.meta["source"]["zarr_format"] == fmt and ds.meta["frame"] == "dp3_camera"
    steps = torch.cat([ds.train, ds.val])
    assert sorted(steps.get(keys.EPISODE).unique().tolist()) == [0, 1, 2]
    starts = np.concatenate([[0], np.cumsum(LENGTHS)[:-1]])
    for td in steps:  # every sampled point is a recorded point of the same step
        g = starts[int(td[keys.EPISODE])] + int(td[keys.STEP])
        rec = torch.from_numpy(cloud[g, :, :3])
        assert (td[keys.POINT_CLOUD][:, None] - rec[None]).norm(dim=-1).amin(1).max() < 1e-7
    assert steps.get(keys.ACTION).shape[1:] == (4,)  # rotation "none": kept as recorded
    assert ds.layout.rotation == "none"


def _recorded_match(td, cloud: np.ndarray, starts) -> np.ndarray:
    """Index of the recorded point each sampled point of step ``td`` is (asserted exact)."""
    rec = torch.from_numpy(cloud[starts[int(td[keys.EPISODE])] + int(td[keys.STEP]), :, :3])
    dist, idx = (td[keys.POINT_CLOUD][:, None] - rec[None]).norm(dim=-1).min(1)
    assert dist.max() < 1e-7
    return idx.numpy()


def test_dp3_colours_follow_their_points_and_the_name_loses_the_suffix(tmp_path):
    src, cloud = _write_dp3(tmp_path / "reach_expert.zarr", 2)
    out = import_zarr(src, tmp_path / "out", ImportSettings(num_points=64, val_episodes=1,
                                                            crop_low=[-0.2, -0.2, -0.2],
                                                            crop_high=[0.2, 0.2, 0.2]))
    ds = load_real_dataset(out)
    assert ds.meta["task"] == "reach_expert"  # not "reach_expert.zarr"
    assert ds.meta["keys"][keys.POINT_RGB] == {"shape": [64, 3], "dtype": "float32"}
    steps = torch.cat([ds.train, ds.val])
    starts = np.concatenate([[0], np.cumsum(LENGTHS)[:-1]])
    for td in steps:  # each point keeps its own recorded colour (0-255 -> [0, 1])
        idx = _recorded_match(td, cloud, starts)
        g = starts[int(td[keys.EPISODE])] + int(td[keys.STEP])
        np.testing.assert_allclose(td[keys.POINT_RGB].numpy(), cloud[g, idx, 3:] / 255.0,
                                   rtol=0, atol=1e-7)
    dropped = import_zarr(src, tmp_path / "plain", ImportSettings(num_points=32),
                          color_scale="none")
    assert keys.POINT_RGB not in load_real_dataset(dropped).train.keys()
    xyz, _ = _write_dp3(tmp_path / "xyz.zarr", 3, channels=3)
    assert keys.POINT_RGB not in load_real_dataset(import_zarr(
        xyz, tmp_path / "xyz", ImportSettings(num_points=32))).train.keys()


def test_dp3_colours_in_0_1_and_bad_colours(tmp_path):
    src, cloud = _write_dp3(tmp_path / "b.zarr", 3, (4, 4))
    g = zarr.open_group(str(src), mode="r+")
    unit = cloud.copy()
    unit[..., 3:] /= 255.0
    g["data/point_cloud"][:] = unit
    for scale in ("auto", "1"):
        out = import_zarr(src, tmp_path / scale, ImportSettings(num_points=300, val_episodes=1),
                          color_scale=scale)
        rgb = load_real_dataset(out).train.get(keys.POINT_RGB)
        assert rgb.max() > 0.9 and rgb.min() >= 0  # kept as 0-1, not divided again
    unit[2, 5, 4] = -3.0
    g["data/point_cloud"][:] = unit
    with pytest.raises(RecordingError, match=r"b.zarr/data/point_cloud\[0:4\]: point colours "
                                             r"span \[-3, .*--color-scale 255.*none"):
        import_zarr(src, tmp_path / "out", ImportSettings(num_points=32))
    _nothing_written(tmp_path)
    g2 = zarr.open_group(str(tmp_path / "c.zarr"), mode="w")
    g2.create_array("data/point_cloud", data=np.zeros((3, 10, 4), np.float32))
    g2.create_array("data/action", data=np.zeros((3, 4), np.float32))
    g2.create_array("data/state", data=np.zeros((3, 2), np.float32))
    g2.create_array("meta/episode_ends", data=np.array([3]))
    with pytest.raises(RecordingError, match=r"c.zarr/data/point_cloud has shape \(3, 10, 4\); "
                                             r"DP3 clouds are \(T, P, 3\) xyz or \(T, P, 6\)"):
        import_zarr(tmp_path / "c.zarr", tmp_path / "out", ImportSettings(num_points=8))
    with pytest.raises(RecordingError, match="unknown colour scale 'rgb'.*--color-scale"):
        import_zarr(src, tmp_path / "out", ImportSettings(num_points=8), color_scale="rgb")


def test_dp3_images_are_kept_as_pixels_when_asked(tmp_path):
    total = sum(LENGTHS)
    img = np.random.default_rng(3).integers(0, 256, (total, 12, 16, 3), dtype=np.uint8)
    src, cloud = _write_dp3(tmp_path / "b.zarr", 2, img=img)
    settings = ImportSettings(num_points=32, val_episodes=1, store_pixels=True)
    ds = load_real_dataset(import_zarr(src, tmp_path / "out", settings))
    assert ds.meta["keys"][keys.PIXELS] == {"shape": [12, 16, 3], "dtype": "uint8"}
    starts = np.concatenate([[0], np.cumsum(LENGTHS)[:-1]])
    for td in torch.cat([ds.train, ds.val]):
        g = starts[int(td[keys.EPISODE])] + int(td[keys.STEP])
        np.testing.assert_array_equal(td[keys.PIXELS].numpy(), img[g])
    plain = load_real_dataset(import_zarr(src, tmp_path / "plain", ImportSettings(num_points=32)))
    assert keys.PIXELS not in plain.train.keys()  # only when asked


@pytest.mark.parametrize("img, match", [
    (np.zeros((17, 12, 16, 3), np.uint8), r"data/img has 17 steps but data/action has 18"),
    (np.zeros((18, 3, 12, 16), np.uint8), r"data/img is uint8 \(18, 3, 12, 16\).*channels last"),
    (np.zeros((18, 12, 16, 3), np.float32), r"data/img is float32.*needs uint8"),
    (None, r"--store-pixels: .*b.zarr has no data/img.*drop --store-pixels"),
])
def test_dp3_bad_images(tmp_path, img, match):
    src, _ = _write_dp3(tmp_path / "b.zarr", 3, img=img)
    with pytest.raises(RecordingError, match=match):
        import_zarr(src, tmp_path / "out", ImportSettings(num_points=32, store_pixels=True))
    _nothing_written(tmp_path)


def test_dp3_zarr_from_depth_with_calibration(tmp_path):
    cal = one_camera()
    c = cal.cameras[0]
    depth = np.stack([render(c) for _ in range(sum(LENGTHS))]).astype(np.float32)
    metric = dataclasses.replace(c, depth_scale=1.0)  # DP3 stores depth in metres
    src, _ = _write_dp3(tmp_path / "buf.zarr", 2, depth=depth)
    out = import_zarr(src, tmp_path / "out", _settings(actions=ActionLayout()),
                      calibration=CameraRig((metric,)))
    pts = load_real_dataset(out).train.get(keys.POINT_CLOUD).reshape(-1, 3).numpy()
    assert np.all(np.abs(pts[:, 2] - 0.2) < 1e-5)  # exact depth: exactly on the box top


# --- bad input: each error names the file and the fix; nothing is half-written ------------

def _nothing_written(tmp_path: Path) -> None:
    assert not (tmp_path / "out").exists()
    assert not list(tmp_path.glob(".out*"))  # no temporary directory left behind


def test_missing_calibration(tmp_path):
    cal = one_camera()
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3, 3)), cal)
    (src / "meta" / "calibration.yaml").unlink()
    with pytest.raises(CalibrationError, match="no meta/calibration.yaml.*--calibration"):
        import_lerobot(src, tmp_path / "out", _settings())
    with pytest.raises(CalibrationError, match="no calibration file at .*nope.yaml"):
        import_lerobot(src, tmp_path / "out", _settings(), calibration=tmp_path / "nope.yaml")
    _nothing_written(tmp_path)


def test_millimetres_read_as_metres(tmp_path):
    cal = one_camera()
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3, 3)), cal)
    wrong = CameraRig((dataclasses.replace(cal.cameras[0], depth_scale=1.0),),
                      source=str(tmp_path / "cal.yaml"))
    wrong.save(tmp_path / "cal.yaml")
    # LeRobot records the unit: the calibration must agree with it
    with pytest.raises(CalibrationError, match=r"depth_unit 'mm'.*'front'.*depth_scale 1.0"):
        import_lerobot(src, tmp_path / "out", _settings(), calibration=tmp_path / "cal.yaml")
    # without a recorded unit, the depth medians give it away
    info_path = src / "meta/info.json"
    info = json.loads(info_path.read_text())
    del info["features"]["observation.images.front_depth"]["info"]["depth_unit"]
    info_path.write_text(json.dumps(info))
    with pytest.raises(CalibrationError,
                       match=r"episode 0.*not a plausible.*depth_scale: 0.001.*cal.yaml"):
        import_lerobot(src, tmp_path / "out", _settings(), calibration=tmp_path / "cal.yaml")
    _nothing_written(tmp_path)


def test_image_size_mismatch(tmp_path):
    cal = one_camera()
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3, 3)), cal)
    c = cal.cameras[0]
    # intrinsics consistent with themselves (a principal point outside the image would be
    # refused when the calibration is read), but for half-size frames
    bad = CameraRig((c.scaled(24, 32),), source="cal.yaml")
    with pytest.raises(CalibrationError, match=r"are 48x64 .* image_size \[24, 32\]"):
        import_lerobot(src, tmp_path / "out", _settings(), calibration=bad)
    _nothing_written(tmp_path)


def test_missing_camera_key(tmp_path):
    cal = one_camera()
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3, 3)), cal)
    keyless = CameraRig((dataclasses.replace(cal.cameras[0], key=None),), source="cal.yaml")
    import_lerobot(src, tmp_path / "found", _settings(), calibration=keyless)  # the only depth
    bad = CameraRig((dataclasses.replace(cal.cameras[0], key="observation.images.wrist"),),
                    source="cal.yaml")
    with pytest.raises(RecordingError,
                       match=r"info.json has no feature 'observation.images.wrist'.*key"):
        import_lerobot(src, tmp_path / "out", _settings(), calibration=bad)
    _nothing_written(tmp_path)


def test_nan_actions(tmp_path):
    cal = one_camera()
    eps = _episodes(cal, (3, 4))
    eps[1].action[2, 5] = np.nan
    src = write_lerobot(tmp_path / "src", eps, cal)
    with pytest.raises(RecordingError, match=r"episode 1 \(.*src episode 1\): NaN/inf actions "
                                             r"at frames \[2\]; repair or drop"):
        import_lerobot(src, tmp_path / "out", _settings())
    _nothing_written(tmp_path)


def test_streams_disagreeing_in_length(tmp_path):
    src, _ = _write_dp3(tmp_path / "buf.zarr", 3, state_len_delta=-2)
    with pytest.raises(RecordingError, match=r"buf.zarr: data/state has 16 steps but data/action "
                                             r"has 18.*re-export"):
        import_zarr(src, tmp_path / "out", ImportSettings(num_points=32))
    cal = CameraRig((dataclasses.replace(one_camera().cameras[0], depth_scale=1.0),))
    eps = _episodes(cal, (3, 4))  # in-memory depth in metres
    eps[1].depth["front"] = eps[1].depth["front"][:3]
    from lift3d_rl.data.recordings import import_episodes

    with pytest.raises(RecordingError, match=r"episode 1 .*disagree in length \(action 4, .*"
                                             r"front frames 3\)"):
        import_episodes(eps, tmp_path / "out", _settings(), calibration=cal, source={})
    _nothing_written(tmp_path)


def test_wrong_action_layout_and_existing_output(tmp_path):
    cal = one_camera()
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3, 3)), cal)
    with pytest.raises(RecordingError, match="8 columns.*needs 7.*--action-rotation"):
        import_lerobot(src, tmp_path / "out", _settings(actions=ActionLayout(rotation="euler")))
    _nothing_written(tmp_path)
    out = import_lerobot(src, tmp_path / "out", _settings())
    before = (out / "metadata.json").read_text()
    with pytest.raises(FileExistsError, match="--overwrite"):
        import_lerobot(src, out, _settings(num_points=32))
    assert (out / "metadata.json").read_text() == before  # the user's dataset is untouched


def test_corrupted_import_is_detected(tmp_path):
    cal = one_camera()
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3, 3)), cal)
    out = import_lerobot(src, tmp_path / "out", _settings())
    meta = json.loads((out / "metadata.json").read_text())
    victim = out / sorted(meta["files"])[0]
    data = bytearray(victim.read_bytes())
    data[0] ^= 0xFF
    victim.write_bytes(bytes(data))
    with pytest.raises(DatasetCorruptedError, match="checksums.*import again"):
        load_real_dataset(out)


def test_command_line_importers(tmp_path, capsys):
    from lift3d_rl.data.lerobot import recordings as lr
    from lift3d_rl.data.recordings import dp3_zarr as iz

    cal = one_camera()
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3, 3)), cal, version="v3.0")
    out = tmp_path / "a"
    assert lr.main([str(src), "--out", str(out), "--num-points", "32",
                    "--action-rotation", "quat_xyzw", "--val-episodes", "1",
                    "--crop-low", "-1", "-1", "0.01", "--crop-high", "1", "1", "1"]) == 0
    assert "train: 1 episodes" in capsys.readouterr().out
    assert load_real_dataset(out).layout == QUAT
    buf, _ = _write_dp3(tmp_path / "b.zarr", 2)
    out = tmp_path / "b"
    assert iz.main([str(buf), "--out", str(out), "--num-points", "32",
                    "--frame", "robot_base"]) == 0
    assert load_real_dataset(out).meta["frame"] == "robot_base"


def _log_code_step(depth_m: np.ndarray) -> np.ndarray:
    """Metres spanned by one of LeRobot's default 12-bit log codes at ``depth_m``."""
    return (depth_m + 3.5) * (np.log(13.5) - np.log(3.51)) / 4095


@pytest.mark.parametrize("version", ["v2.1", "v3.0"])
def test_12_bit_log_depth_video_is_dequantised(tmp_path, version):
    """LeRobot's default depth video (12-bit log codes, HEVC gray12le) decodes to the
    recorded depth within half a code; zero readings stay zero. (The old reader took the
    codes for millimetres: a 12-bit code of 3000 read as 3.0 m is ~1.35 m in truth.)"""
    cal = one_camera()
    eps = _episodes(cal, (4, 3))
    src = write_lerobot(tmp_path / "src", eps, cal, version=version, depth_format="video")
    info = json.loads((src / "meta/info.json").read_text())
    feat = info["features"]["observation.images.front_depth"]
    assert feat["info"]["video.pix_fmt"] == "gray12le" and feat["info"]["video.use_log"] is True
    out = import_lerobot(src, tmp_path / "out", _settings(val_episodes=0, store_depth=True))
    depth = load_real_dataset(out).train.get(keys.DEPTH).numpy()
    ref = np.concatenate([quantize_depth(ep.depth["front"]) for ep in eps]) * 1e-3
    seen = ref > 0
    assert (depth[~seen] == 0).all() and (depth[seen] > 0).all()
    err = np.abs(depth[seen] - ref[seen])
    assert (err <= 0.5 * _log_code_step(ref[seen]) + 1e-6).all(), err.max()
    assert err.max() > 1e-4  # really quantised (not a lossless path by accident)


def test_linear_depth_video_uses_its_recorded_range(tmp_path):
    cal = one_camera()
    eps = _episodes(cal, (3,))
    src = write_lerobot(tmp_path / "src", eps, cal, version="v3.0", depth_format="video",
                        depth_video={"use_log": False, "depth_min": 0.01, "depth_max": 2.0})
    out = import_lerobot(src, tmp_path / "out", _settings(val_episodes=0, store_depth=True))
    depth = load_real_dataset(out).train.get(keys.DEPTH).numpy()
    ref = quantize_depth(eps[0].depth["front"]) * 1e-3
    seen = ref > 0
    assert np.abs(depth[seen] - ref[seen]).max() <= 0.5 * 1.99 / 4095 + 1e-6


@pytest.mark.parametrize(("edit", "match"), [
    (lambda i: [i.pop(k) for k in ("video.depth_min", "video.depth_max", "video.shift",
                                   "video.use_log")],
     r"info\.json: features\['observation.images.front_depth'\]\.info has a 12-bit depth "
     r"video \(gray12le\) but no quantisation parameters.*video\.depth_min"),
    (lambda i: i.pop("video.shift"), r"records .*but not \['video\.shift'\]"),
    (lambda i: i.update({"video.use_log": "yes"}), r"\['video\.use_log'\] is 'yes'"),
    (lambda i: i.update({"video.pix_fmt": "yuv420p"}),
     r"\['video\.pix_fmt'\] is 'yuv420p': not a depth video encoding"),
    (lambda i: i.update({"video.pix_fmt": "gray"}), r"gray \(8 bits\) cannot hold LeRobot"),
    (lambda i: i.update({"depth_unit": "cm"}), r"\['depth_unit'\] is 'cm'.*\['m', 'mm'\]"),
    (lambda i: i.update({"video.depth_max": 0.005}), r"need 0 <= video\.depth_min < video"),
])
def test_depth_video_that_cannot_be_decoded_is_refused(tmp_path, edit, match):
    """A depth video whose encoding info.json does not pin down is an error naming the
    field, never a guess (a 12-bit video without its parameters is not linear mm)."""
    cal = one_camera()
    src = write_lerobot(tmp_path / "src", _episodes(cal, (3,)), cal, version="v3.0",
                        depth_format="video")
    info_path = src / "meta/info.json"
    info = json.loads(info_path.read_text())
    edit(info["features"]["observation.images.front_depth"]["info"])
    info_path.write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=match):
        import_lerobot(src, tmp_path / "out", _settings(val_episodes=0))
    _nothing_written(tmp_path)


def test_depth_video_export_without_libx265_says_what_to_do(tmp_path, monkeypatch):
    import imageio_ffmpeg

    def no_x265(*args, **kwargs):
        def writer():
            raise OSError("Unknown encoder 'libx265'")
            yield
        return writer()

    monkeypatch.setattr(imageio_ffmpeg, "write_frames", no_x265)
    cal = one_camera()
    with pytest.raises(RuntimeError, match=r"HEVC gray12le.*depth_format='tiff'.*libx265"):
        write_lerobot(tmp_path / "src", _episodes(cal, (2,)), cal, depth_format="video")
    assert list(tmp_path.iterdir()) == []  # nothing half-written
