"""The static-camera fast path of ``backproject`` (box -> per-pixel depth range) returns
exactly the dense path's points, and the transform takes it only for unmoved cameras."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import toy_camera, toy_depth
from tensordict import TensorDict

from lift3d_rl.cameras import PinholeCamera, backproject
from lift3d_rl.envs.transforms import DepthToPointCloud


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


@pytest.mark.parametrize(
    "low,high",
    [([-0.3, -0.3, 0.05], [0.3, 0.3, 0.5]),  # only the box top survives
     ([-1.0, -1.0, -0.01], [1.0, 1.0, 0.2]),  # floor and box
     ([0.2, 0.2, 0.0], [0.25, 0.9, 0.05]),  # a thin sliver
     ([5.0, 5.0, 5.0], [6.0, 6.0, 6.0])],  # nothing
)  # fmt: skip
def test_static_path_equals_dense_path_on_the_toy_scene(low, high):
    cam = toy_camera(32)
    depth = toy_depth(32, 10, 12)  # includes NaN, inf, far-plane and zero pixels
    dense = backproject(depth, cam, low=low, high=high)
    fast = backproject(depth, cam, low=low, high=high, static=True)
    assert _same(dense, fast)


def test_static_path_equals_dense_path_for_tilted_cameras_and_random_depth():
    rng = np.random.default_rng(0)
    for trial in range(20):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        cam = PinholeCamera.from_arrays(
            float(rng.uniform(30, 90)), 24, 24, rng.uniform(-1, 1, 3), q, far=20.0
        )
        depth = rng.uniform(0.01, 3.0, (24, 24)).astype(np.float32)
        depth.flat[rng.integers(0, depth.size, 10)] = np.nan
        cloud = backproject(depth, cam)
        cloud = cloud[np.isfinite(cloud).all(-1)]
        # A box through the middle of the cloud: points inside, outside and near faces.
        low, high = np.quantile(cloud, 0.2, axis=0), np.quantile(cloud, 0.8, axis=0)
        dense = backproject(depth, cam, low=low, high=high)
        fast = backproject(depth, cam, low=low, high=high, static=True)
        assert _same(dense, fast), trial
        assert np.isfinite(dense).all(-1).sum() > 0, trial


def test_transform_uses_the_static_path_only_for_an_unmoved_camera(monkeypatch):
    from lift3d_rl.envs.transforms import points as points_module

    calls = []
    real = points_module.backproject

    def spy(*args, **kwargs):
        calls.append(kwargs["static"])
        return real(*args, **kwargs)

    monkeypatch.setattr(points_module, "backproject", spy)
    t = DepthToPointCloud(toy_camera(32), crop_low=[-1, -1, -0.01], crop_high=[1, 1, 0.2])
    td = TensorDict({"depth": torch.from_numpy(toy_depth(32, 10, 12))})
    first = t(td.clone())["point_cloud"]
    second = t(td.clone())["point_cloud"]
    moved = PinholeCamera.from_arrays(60.0, 32, 32, [0.0, 0.01, 1.0], np.eye(3), far=50.0)
    t.camera = moved
    t(td.clone())
    assert calls == [False, True, False]
    torch.testing.assert_close(first, second, equal_nan=True, rtol=0, atol=0)
