"""Simulator-free tests of the point-cloud transforms (toy env, hand-made tensors, RBs)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from conftest import TOY_BOX_TOP, TOY_HEIGHT, ToyDepthEnv, toy_camera, toy_depth
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import CatTensors, Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from lift3d_rl import geometry, keys
from lift3d_rl.cameras import PinholeCamera, backproject
from lift3d_rl.cameras.pinhole import focal_length, is_upside_down, pixel_rays
from lift3d_rl.envs import (
    CropBox,
    DepthToPointCloud,
    FarthestPointSample,
    NormalizePointCloud,
    RobotState,
    fps_indices,
)

LOW, HIGH = [-1.0, -1.0, 0.05], [1.0, 1.0, 0.5]


def _valid(points: np.ndarray | torch.Tensor) -> np.ndarray:
    pts = np.asarray(points)
    return pts[~np.isnan(pts).any(-1)]


# --- cameras and back-projection ------------------------------------------------------
def test_focal_length_matches_fovy():
    assert focal_length(45.0, 224) == pytest.approx(270.4, abs=0.05)
    assert focal_length(60.0, 224) == pytest.approx(194.0, abs=0.05)


def test_backprojection_of_known_scene_is_metric_world_geometry():
    size = 32
    cam = toy_camera(size)
    depth = toy_depth(size, box_row=10, box_col=5)
    pts = backproject(depth, cam).reshape(size, size, 3)
    f = focal_length(60.0, size)
    # Floor pixel (v=20, u=25): independent pinhole formula, camera looking down.
    u, v = 25, 20
    expected = [(u + 0.5 - size / 2) / f * TOY_HEIGHT, -(v + 0.5 - size / 2) / f * TOY_HEIGHT, 0.0]
    np.testing.assert_allclose(pts[v, u], expected, atol=1e-6)
    # The box top is at z = 0.1 and the floor at z = 0, everywhere.
    np.testing.assert_allclose(pts[12, 7, 2], TOY_BOX_TOP, atol=1e-6)
    floor = np.ones((size, size), bool)
    floor[10:16, 5:11] = False
    floor[0, :4] = False
    np.testing.assert_allclose(pts[floor][:, 2], 0.0, atol=1e-6)


def test_nan_inf_zero_and_far_plane_depth_are_dropped():
    size = 32
    pts = backproject(toy_depth(size, 10, 5), toy_camera(size)).reshape(size, size, 3)
    assert np.isnan(pts[0, :4]).all()  # NaN, +inf, 49 m (far plane 50 m), 0
    assert np.isfinite(pts[0, 4:]).all()
    assert np.isfinite(pts[1:]).all()


def test_upside_down_camera_back_projects_its_upright_image_onto_the_plane():
    # A tilted camera whose up axis points below the horizon: its stored (upright) image is
    # the raw frame rotated by 180 degrees. Depth of the plane z = 0 per raw pixel, then
    # rotated; back-projection must land every pixel on the plane.
    angle = np.deg2rad(30.0)
    # camera x = world x; camera y (up) points down-ish; camera looks along -z_cam.
    y_axis = np.array([0.0, np.sin(angle), -np.cos(angle)])
    z_axis = np.cross([1.0, 0.0, 0.0], y_axis)
    rot = np.stack([[1.0, 0.0, 0.0], y_axis, z_axis], axis=1)
    assert is_upside_down(rot)
    size = 24
    cam = PinholeCamera.from_arrays(45.0, size, size, [0.0, -1.0, 1.0], rot)
    rays = pixel_rays(45.0, size, size) @ rot.T  # raw-frame world rays
    t = -cam.position[2] / rays[:, 2]
    raw_depth = t.reshape(size, size).astype(np.float32)
    upright = raw_depth[::-1, ::-1]
    pts = backproject(upright, cam)
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-5)
    # Without the 180-degree convention the same depth would leave the plane.
    wrong = backproject(raw_depth, cam)
    assert np.abs(wrong[:, 2]).max() > 0.05


def test_backproject_rejects_mismatched_size():
    with pytest.raises(ValueError, match="does not match"):
        backproject(np.ones((8, 8), np.float32), toy_camera(16))


def test_batched_backprojection_equals_per_sample():
    cam = toy_camera(16)
    depth = np.stack([toy_depth(16, 2, 3), toy_depth(16, 5, 6)])
    batched = backproject(depth, cam)
    for i in range(2):
        np.testing.assert_array_equal(batched[i], backproject(depth[i], cam))


# --- crop -------------------------------------------------------------------------------
def test_crop_box_turns_outside_points_into_nan_rows():
    pts = torch.tensor([[0.0, 0.0, 0.1], [0.0, 0.0, 0.0], [2.0, 0.0, 0.1], [float("nan")] * 3])
    out = CropBox(LOW, HIGH)(TensorDict({keys.POINT_CLOUD: pts}))[keys.POINT_CLOUD]
    assert torch.equal(out[0], pts[0])
    assert out[1:].isnan().all()


def test_fused_crop_equals_separate_crop_box():
    cam = toy_camera(32)
    depth = torch.from_numpy(toy_depth(32, 10, 5))
    fused = DepthToPointCloud(cam, crop_low=LOW, crop_high=HIGH)(TensorDict({keys.DEPTH: depth}))
    chain = Compose(DepthToPointCloud(cam), CropBox(LOW, HIGH))(TensorDict({keys.DEPTH: depth}))
    torch.testing.assert_close(fused[keys.POINT_CLOUD], chain[keys.POINT_CLOUD], equal_nan=True)
    valid = _valid(fused[keys.POINT_CLOUD])
    assert len(valid) == 36  # only the 6x6 box top is above z = 0.05
    np.testing.assert_allclose(valid[:, 2], TOY_BOX_TOP, atol=1e-6)


def test_bad_crop_boxes_are_rejected():
    with pytest.raises(ValueError, match="low < high"):
        CropBox([0, 0, 1], [1, 1, 0])
    with pytest.raises(ValueError, match="3 values"):
        CropBox([0, 0], [1, 1])
    with pytest.raises(ValueError, match="both crop_low and crop_high"):
        DepthToPointCloud(toy_camera(), crop_low=[0, 0, 0])


# --- farthest point sampling ---------------------------------------------------------------
def test_fps_methods_agree_with_reference_torch_fps():
    gen = torch.Generator().manual_seed(0)
    pts = torch.rand(600, 3, generator=gen)
    exact = fps_indices(pts.numpy(), 64, "exact")
    ref = geometry.farthest_point_sample(pts[None], 64, start=0)[0].numpy()
    np.testing.assert_array_equal(exact, ref)  # same order, from index 0
    # fpsample's bucket FPS maps start_idx through its KD ordering, so it starts elsewhere
    # (deterministically); from that start it is exactly FPS.
    bucket = fps_indices(pts.numpy(), 64, "bucket")
    np.testing.assert_array_equal(bucket, fps_indices(pts.numpy(), 64, "bucket"))
    ref_b = geometry.farthest_point_sample(pts[None], 64, start=int(bucket[0]))[0].numpy()
    np.testing.assert_array_equal(bucket, ref_b)


def test_fps_spreads_points_better_than_random_indices():
    gen = torch.Generator().manual_seed(1)
    # A dense cluster plus a sparse tail: FPS must reach the tail, random picks mostly not.
    pts = torch.cat([torch.rand(2000, 3, generator=gen) * 0.05, torch.rand(50, 3, generator=gen)])
    out = FarthestPointSample(32)(TensorDict({keys.POINT_CLOUD: pts}))[keys.POINT_CLOUD]
    rand = pts[torch.randperm(len(pts), generator=gen)[:32]]

    def min_gap(x):
        d = torch.cdist(x, x) + torch.eye(len(x)) * 10
        return d.min().item()

    assert min_gap(out) > 5 * min_gap(rand)


def test_sampling_drops_nan_rows_and_counts_survivors():
    pts = torch.rand(100, 3)
    pts[::2] = float("nan")
    pts[1, 2] = float("inf")  # a single non-finite coordinate invalidates its row
    td = FarthestPointSample(16)(TensorDict({keys.POINT_CLOUD: pts}))
    assert td[keys.POINT_CLOUD].shape == (16, 3)
    assert torch.isfinite(td[keys.POINT_CLOUD]).all()
    assert td[keys.NUM_VALID_POINTS].tolist() == [49]
    batched = FarthestPointSample(16)(TensorDict({keys.POINT_CLOUD: pts[None]}, batch_size=[1]))
    assert batched[keys.NUM_VALID_POINTS].tolist() == [[49]]
    assert td[keys.NUM_VALID_POINTS].dtype == torch.int64


def test_too_few_points_pad_with_copies_of_real_points_and_warn_once():
    pts = torch.full((40, 3), float("nan"))
    pts[:5] = torch.arange(15.0).reshape(5, 3) + 1.0  # no point is at the origin
    t = FarthestPointSample(32)
    with pytest.warns(RuntimeWarning, match="only 5 points survived"):
        out = t(TensorDict({keys.POINT_CLOUD: pts.clone()}))
    cloud = out[keys.POINT_CLOUD]
    assert cloud.shape == (32, 3)
    assert not (cloud == 0).all(-1).any()  # never zero padding
    real = {tuple(p) for p in pts[:5].tolist()}
    assert {tuple(p) for p in cloud.tolist()} == real  # every padded point is a real one
    assert out[keys.NUM_VALID_POINTS].item() == 5
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t(TensorDict({keys.POINT_CLOUD: pts.clone()}))  # second time: no warning


def test_empty_cloud_raises_a_clear_error():
    with pytest.raises(ValueError, match="crop box"):
        FarthestPointSample(4)(TensorDict({keys.POINT_CLOUD: torch.full((8, 3), float("nan"))}))


def test_sampling_is_deterministic_and_gathers_companions():
    pts = torch.rand(300, 3)
    rgb = pts.clone() * 0.5  # colour tied to position
    td = TensorDict({keys.POINT_CLOUD: pts, keys.POINT_RGB: rgb})
    a = FarthestPointSample(20)(td.clone())
    b = FarthestPointSample(20)(td.clone())
    assert torch.equal(a[keys.POINT_CLOUD], b[keys.POINT_CLOUD])
    torch.testing.assert_close(a[keys.POINT_RGB], a[keys.POINT_CLOUD] * 0.5)


def test_batched_torch_path_matches_numpy_path():
    clouds = torch.rand(3, 200, 3)
    clouds[1, 50:] = float("nan")
    batched = FarthestPointSample(24)(TensorDict({keys.POINT_CLOUD: clouds}, batch_size=[3]))
    for i in range(3):
        # fpsample's exact FPS and the torch FPS both start at the first valid point.
        single = FarthestPointSample(24, method="exact")(TensorDict({keys.POINT_CLOUD: clouds[i]}))
        assert torch.equal(batched[keys.POINT_CLOUD][i], single[keys.POINT_CLOUD])
    assert batched[keys.NUM_VALID_POINTS].tolist() == [[200], [50], [200]]


def test_bad_sampler_arguments():
    with pytest.raises(ValueError, match="expected one of"):
        FarthestPointSample(8, method="random")
    with pytest.raises(ValueError, match="positive"):
        FarthestPointSample(0)


# --- full chain on the toy env -----------------------------------------------------------
def _toy_chain(num_points: int = 16, rgb: bool = False) -> Compose:
    cam = toy_camera(32)
    return Compose(
        RobotState(),
        DepthToPointCloud(cam),
        CropBox(LOW, HIGH),
        FarthestPointSample(num_points),
    )


def test_chain_on_toy_env_passes_check_env_specs_and_transforms_reset(toy_env: ToyDepthEnv):
    env = TransformedEnv(toy_env, _toy_chain())
    check_env_specs(env)
    td = env.reset()
    # The first observation of the episode is transformed too (custom _reset).
    assert td[keys.POINT_CLOUD].shape == (16, 3)
    np.testing.assert_allclose(td[keys.POINT_CLOUD][:, 2].numpy(), TOY_BOX_TOP, atol=1e-6)
    assert td[keys.NUM_VALID_POINTS].item() == 36
    rollout = env.rollout(3)
    assert rollout["next", keys.POINT_CLOUD].shape == (3, 16, 3)
    assert rollout["next", keys.ROBOT_STATE][:, 0].tolist() == [1.0, 2.0, 3.0]
    # The box moves one pixel per step, so the clouds differ between steps.
    assert not torch.equal(
        rollout["next", keys.POINT_CLOUD][0], rollout["next", keys.POINT_CLOUD][1]
    )


def test_chain_outside_a_serial_env_of_two_toy_envs():
    from torchrl.envs import SerialEnv

    env = TransformedEnv(SerialEnv(2, ToyDepthEnv), _toy_chain())
    check_env_specs(env)
    td = env.reset()
    assert td[keys.POINT_CLOUD].shape == (2, 16, 3)
    env.close()


def test_sim_free_transforms_on_replay_buffer_samples():
    n, size = 6, 32
    depth = torch.stack([torch.from_numpy(toy_depth(size, 10, 4 + i)) for i in range(n)])
    cloud = backproject(depth.numpy(), toy_camera(size))
    data = TensorDict({keys.POINT_CLOUD: torch.from_numpy(cloud)}, batch_size=[n])
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(n), batch_size=4)
    rb.extend(data)
    rb.append_transform(CropBox(LOW, HIGH))
    rb.append_transform(FarthestPointSample(8))
    rb.append_transform(NormalizePointCloud("box", low=LOW, high=HIGH))
    sample = rb.sample()
    assert sample[keys.POINT_CLOUD].shape == (4, 8, 3)
    z = sample[keys.POINT_CLOUD][..., 2]
    expected = (TOY_BOX_TOP - LOW[2]) / (HIGH[2] - LOW[2]) * 2 - 1
    torch.testing.assert_close(z, torch.full_like(z, expected))
    assert rb.storage[0][keys.POINT_CLOUD].shape == (size * size, 3)  # storage stays raw


def test_point_rgb_follows_its_points_and_concatenates_to_n_by_6():
    cam = toy_camera(32)
    depth = torch.from_numpy(toy_depth(32, 10, 5))
    pixels = torch.zeros(32, 32, 3, dtype=torch.uint8)
    pixels[10:16, 5:11] = torch.tensor([255, 0, 0], dtype=torch.uint8)  # the box is red
    chain = Compose(
        DepthToPointCloud(cam, crop_low=LOW, crop_high=HIGH, rgb_key=keys.PIXELS),
        FarthestPointSample(8),
        CatTensors([keys.POINT_CLOUD, keys.POINT_RGB], out_key="xyzrgb", del_keys=False),
    )
    td = chain(TensorDict({keys.DEPTH: depth, keys.PIXELS: pixels}))
    assert td[keys.POINT_RGB].tolist() == [[1.0, 0.0, 0.0]] * 8
    assert td["xyzrgb"].shape == (8, 6)


def test_normalize_modes():
    pts = torch.tensor([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    box = NormalizePointCloud("box", low=[0, 0, 0], high=[2, 2, 2])(
        TensorDict({keys.POINT_CLOUD: pts})
    )
    assert box[keys.POINT_CLOUD].tolist() == [[-1.0, -1.0, -1.0], [1.0, -1.0, -1.0]]
    sphere = NormalizePointCloud("unit_sphere")(TensorDict({keys.POINT_CLOUD: pts}))
    assert sphere[keys.POINT_CLOUD].tolist() == [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    with pytest.raises(ValueError, match="expected one of"):
        NormalizePointCloud("minmax")
    with pytest.raises(ValueError, match="needs low and high"):
        NormalizePointCloud("box")


def test_normalize_defaults_need_no_bounds():
    """``NormalizePointCloud()`` works on any cloud; bounds alone pick the box mode."""
    pts = torch.tensor([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    out = NormalizePointCloud()(TensorDict({keys.POINT_CLOUD: pts}))
    assert out[keys.POINT_CLOUD].tolist() == [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    assert NormalizePointCloud(low=[0, 0, 0], high=[2, 2, 2]).mode == "box"
    with pytest.raises(ValueError, match="mode='box' only"):
        NormalizePointCloud("unit_sphere", low=[0, 0, 0], high=[1, 1, 1])


def test_camera_by_name_needs_a_simulator():
    t = DepthToPointCloud("corner")
    with pytest.raises(RuntimeError, match="PinholeCamera"):
        t(TensorDict({keys.DEPTH: torch.ones(8, 8)}))
    with pytest.raises(ValueError, match="batched"):
        t(TensorDict({keys.DEPTH: torch.ones(2, 8, 8)}, batch_size=[2]))
