"""Pictures: point-cloud projection, video frames, PNG/PLY files, the plot's x range."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl import metrics as M
from lift3d_rl.training.plots import success_figure, x_range
from lift3d_rl.training.video import episode_frames
from lift3d_rl.viz import (
    depth_image,
    height_colours,
    project_points,
    read_ply,
    render_point_cloud,
    side_by_side,
    write_ply,
    write_png,
)

BOUNDS = ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])


def test_top_view_puts_points_where_they_are():
    pts = np.array([[0.0, 0.0, 0.5], [1.0, 1.0, 0.5], [0.5, 0.5, 0.5], [1.0, 0.0, 0.5]])
    rows, cols, _ = project_points(pts, 101, BOUNDS, view="top", margin=0)
    # x -> column left to right, y -> row bottom to top, one scale, image filled
    assert cols.tolist() == [0, 100, 50, 100]
    assert rows.tolist() == [100, 0, 50, 100]


def test_render_paints_each_point_coloured_by_height_nearest_on_top():
    low, high = np.array([0.2, 0.2, 0.1]), np.array([0.8, 0.8, 0.9])
    img = render_point_cloud(np.array([[0.2, 0.2, 0.1], [0.8, 0.8, 0.9]]), 64,
                             bounds=(low, high), view="top", point_size=1)
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8
    painted = np.argwhere((img != 255).any(-1))
    assert len(painted) == 2  # one pixel per point, the rest background
    rows, cols, _ = project_points(np.array([[0.2, 0.2, 0.1], [0.8, 0.8, 0.9]]), 64,
                                   (low, high), view="top")
    colours = height_colours(np.array([0.1, 0.9]), 0.1, 0.9)
    assert (img[rows[0], cols[0]] == colours[0]).all()  # lowest: viridis purple
    assert (img[rows[1], cols[1]] == colours[1]).all()  # highest: yellow
    # two points on the same pixel: the one nearer the (top) viewer wins
    img = render_point_cloud(np.array([[0.5, 0.5, 0.9], [0.5, 0.5, 0.1]]), 32,
                             bounds=(low, high), view="top", point_size=3)
    r, c, _ = project_points(np.array([[0.5, 0.5, 0.0]]), 32, (low, high), view="top")
    assert (img[r[0], c[0]] == colours[1]).all()
    assert ((img != 255).any(-1)).sum() == 9  # a 3x3 square


@pytest.mark.parametrize(("view", "distinct"), [("oblique", 8), ("front", 4), ("side", 4)])
def test_every_view_keeps_the_box_inside_the_image(view, distinct):
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    rows, cols, _ = project_points(corners, (48, 64), BOUNDS, view=view)
    assert rows.min() >= 0 and rows.max() < 48 and cols.min() >= 0 and cols.max() < 64
    # a box seen face-on shows 4 corners, the three-quarter view all 8
    assert len(set(zip(rows.tolist(), cols.tolist(), strict=True))) == distinct


def test_nan_points_are_skipped_and_unknown_view_is_named():
    img = render_point_cloud(np.array([[np.nan, 0, 0], [0.5, 0.5, 0.5]]), 16, bounds=BOUNDS)
    assert (img != 255).any()
    with pytest.raises(ValueError, match="expected one of"):
        render_point_cloud(np.zeros((2, 3)), 16, view="isometric")


def test_depth_image_and_side_by_side():
    depth = np.array([[0.0, 1.0], [2.0, np.inf]], np.float32)
    grey = depth_image(depth)
    assert grey.shape == (2, 2, 3)
    assert grey[0, 0, 0] == 0 and grey[1, 1, 0] == 0  # no reading: black
    assert grey[0, 1, 0] > grey[1, 0, 0]  # near is brighter
    row = side_by_side(np.zeros((10, 10, 3), np.uint8), np.zeros((20, 30, 3), np.uint8), gap=2)
    assert row.shape == (10, 10 + 2 + 15, 3)


def _rollout(t: int = 5, with_pixels: bool = True) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    cloud = torch.rand(t, 64, 3, generator=g)
    td = {keys.POINT_CLOUD: cloud,
          "next": {keys.POINT_CLOUD: cloud + 0.01}}
    if with_pixels:
        pix = torch.full((t, 24, 32, 3), 7, dtype=torch.uint8)
        td[keys.PIXELS], td["next"][keys.PIXELS] = pix, pix
    else:
        depth = torch.rand(t, 24, 32, generator=g) + 0.5
        td[keys.DEPTH], td["next"][keys.DEPTH] = depth, depth
    return TensorDict(td, batch_size=[t])


def test_video_frames_show_camera_and_cloud_side_by_side():
    frames = episode_frames(_rollout(5))
    assert frames.shape == (6, 24, 32 + 4 + 24, 3) and frames.dtype == np.uint8
    assert (frames[:, :, :32] == 7).all()  # the camera image, untouched
    cloud = frames[:, :, 36:]
    assert ((cloud != 255).any(-1).sum(axis=(1, 2)) > 20).all()  # every frame has points
    frames = episode_frames(_rollout(3, with_pixels=False))  # depth in place of RGB
    assert frames.shape == (4, 24, 60, 3)
    assert (frames[:, :, :32, 0] == frames[:, :, :32, 1]).all()  # grey


def test_png_and_ply_round_trip(tmp_path):
    img = render_point_cloud(np.random.default_rng(0).random((100, 3)), 32)
    png = write_png(img, tmp_path / "a" / "cloud.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import imageio.v2 as imageio

    assert (imageio.imread(png)[..., :3] == img).all()
    pts = np.random.default_rng(1).random((50, 3)).astype(np.float32)
    ply = write_ply(pts, tmp_path / "cloud.ply")
    assert ply.read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    back, colours = read_ply(ply)
    assert np.array_equal(back, pts)
    assert np.array_equal(colours, height_colours(pts[:, 2]))
    assert not list(tmp_path.rglob(".*"))  # no temp files left


def test_single_evaluation_gets_a_padded_x_range():
    assert x_range([5.0]) == (4.0, 6.0)
    lo, hi = x_range([1.0, 10.0])
    assert lo < 1.0 and hi > 10.0 and hi - lo < 11


def test_success_plot_has_a_legend_and_a_sensible_single_evaluation_range():
    import matplotlib.pyplot as plt

    fig = success_figure([{M.EPOCH: 5, M.EVAL_SUCCESS_RATE: 0.84, M.VAL_LOSS: 0.01}], "t")
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "success rate (%)", "validation loss"]
    assert ax.get_xlim() == (4.0, 6.0)
    assert all(float(t).is_integer() for t in ax.get_xticks())
    plt.close(fig)
