"""DP3 replay buffers written by DP3's own ``ReplayBuffer`` (zarr 2), imported with zarr 3.

The buffers under ``tests/golden/dp3/`` were written by ``scripts/make_dp3_golden.py`` with
3D Diffusion Policy's ``diffusion_policy_3d/common/replay_buffer.py`` (zarr 2 API), the keys,
dtypes and chunks of its own data-collection scripts, of a scene with known geometry (a table
plane and a box sliding on it; ``truth.json``). Each import is checked against that truth:
every point on its surface with that surface's colour, the images, actions, states and
episode boundaries.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from lift3d_rl import keys
from lift3d_rl.data.recordings import ImportSettings, RecordingError, load_real_dataset
from lift3d_rl.data.recordings.dp3_zarr import import_zarr, zarr_format

pytest.importorskip("zarr")

GOLDEN = Path(__file__).parent / "golden" / "dp3"
TRUTH = json.loads((GOLDEN / "truth.json").read_text())
COLOURED = ("metaworld_box_slide.zarr", "realrobot_box_slide.zarr")
TOL = 1e-6  # float32 storage of metre coordinates


def _import(tmp_path: Path, name: str, **kw) -> tuple[dict, torch.Tensor, dict]:
    """Import ``name`` keeping every point; steps sorted by (episode, step)."""
    settings = ImportSettings(num_points=TRUTH["points"], val_episodes=1, **kw)
    ds = load_real_dataset(import_zarr(GOLDEN / name, tmp_path / name, settings))
    steps = torch.cat([ds.train, ds.val])
    order = np.lexsort((steps.get(keys.STEP)[:, 0].numpy(), steps.get(keys.EPISODE)[:, 0].numpy()))
    return ds.meta, steps[torch.from_numpy(order)], TRUTH["buffers"][name]


def _surfaces(points: np.ndarray, centre) -> np.ndarray:
    """Name of the true surface each point lies on ('' if none): plane, box_top, box_side."""
    half = np.asarray(TRUTH["box"]["half_extents"])
    c = np.asarray(centre)
    rel = points - c
    inside = np.abs(rel) <= half + TOL  # within the box's closed extent per axis
    on_plane = (np.abs(points[:, 2] - TRUTH["plane"]["z"]) < TOL) & (
        np.abs(points[:, :2]) <= TRUTH["plane"]["half_extent"] + TOL).all(1) & ~(
        inside[:, 0] & inside[:, 1])
    on_top = (np.abs(rel[:, 2] - half[2]) < TOL) & inside[:, 0] & inside[:, 1]
    on_x = (np.abs(np.abs(rel[:, 0]) - half[0]) < TOL) & inside[:, 1] & inside[:, 2]
    on_y = (np.abs(np.abs(rel[:, 1]) - half[1]) < TOL) & inside[:, 0] & inside[:, 2]
    side = (on_x | on_y) & ~on_top
    return np.select([on_plane, on_top, side], ["plane", "box_top", "box_side"], "")


def _centres() -> list:
    return [c for ep in TRUTH["box"]["centres"] for c in ep]


@pytest.mark.parametrize("name", [*COLOURED, "xyz_box_slide.zarr"])
def test_episodes_actions_states_and_name(tmp_path, name):
    meta, steps, arrays = _import(tmp_path, name)
    assert zarr_format(GOLDEN / name) == 2  # DP3's zarr 2 store, read with zarr 3
    assert meta["task"] == name.removesuffix(".zarr")
    ends = TRUTH["episode_ends"]
    lengths = np.diff([0, *ends])
    assert steps.batch_size[0] == ends[-1] == arrays["action"]["shape"][0]
    episode = steps.get(keys.EPISODE)[:, 0].numpy()
    np.testing.assert_array_equal(episode, np.repeat(np.arange(len(lengths)), lengths))
    np.testing.assert_array_equal(steps.get(keys.STEP)[:, 0].numpy(),
                                  np.concatenate([np.arange(n) for n in lengths]))
    last = steps.get(("next", "done"))[:, 0].numpy()
    np.testing.assert_array_equal(np.flatnonzero(last), np.asarray(ends) - 1)
    action = np.concatenate([np.asarray(a) for a in TRUTH["action"]])
    state = np.concatenate([np.asarray(s) for s in TRUTH["state"]])
    if name.startswith("realrobot"):  # 7-D: position, three rotation zeros, gripper
        action = np.concatenate([action[:, :3], np.zeros((len(action), 3)), action[:, 3:]], 1)
        state = state[:, :7]
    np.testing.assert_allclose(steps.get(keys.ACTION).numpy(), action, rtol=0, atol=TOL)
    np.testing.assert_allclose(steps.get(keys.ROBOT_STATE).numpy(), state, rtol=0, atol=TOL)


@pytest.mark.parametrize("name", COLOURED)
def test_points_lie_on_the_scene_with_their_surface_colour(tmp_path, name):
    _, steps, arrays = _import(tmp_path, name)
    assert arrays["point_cloud"]["shape"][-1] == 6  # xyz + rgb as DP3 wrote it
    colours = {k: np.asarray(v) / 255.0 for k, v in TRUTH["colours_0_255"].items()}
    want = {"plane": TRUTH["plane_points"], "box_top": TRUTH["top_points"],
            "box_side": TRUTH["points"] - TRUTH["plane_points"] - TRUTH["top_points"]}
    for td, centre in zip(steps, _centres(), strict=True):
        pts, rgb = td[keys.POINT_CLOUD].numpy(), td[keys.POINT_RGB].numpy()
        surface = _surfaces(pts, centre)
        assert (surface != "").all(), pts[surface == ""]  # every point on the known scene
        assert {k: int((surface == k).sum()) for k in want} == want  # every point kept
        np.testing.assert_allclose(rgb, np.stack([colours[s] for s in surface]), rtol=0,
                                   atol=1e-7)


def test_sampled_points_keep_their_colours(tmp_path):
    settings = ImportSettings(num_points=24, val_episodes=1, crop_low=[-0.3, -0.3, 0.05],
                              crop_high=[0.3, 0.3, 0.2])  # the plane cropped away
    ds = load_real_dataset(import_zarr(GOLDEN / COLOURED[0], tmp_path / "out", settings))
    colours = {k: np.asarray(v) / 255.0 for k, v in TRUTH["colours_0_255"].items()}
    for td in torch.cat([ds.train, ds.val]):
        e, t = int(td[keys.EPISODE]), int(td[keys.STEP])
        pts, rgb = td[keys.POINT_CLOUD].numpy(), td[keys.POINT_RGB].numpy()
        surface = _surfaces(pts, TRUTH["box"]["centres"][e][t])
        assert set(surface) <= {"box_top", "box_side"}
        np.testing.assert_allclose(rgb, np.stack([colours[s] for s in surface]), atol=1e-7)


@pytest.mark.parametrize("name", COLOURED)
def test_images_are_the_top_down_view(tmp_path, name):
    _, steps, arrays = _import(tmp_path, name, store_pixels=True)
    im = TRUTH["image"]
    size, half = im["size"], TRUTH["plane"]["half_extent"]
    assert arrays["img"] == {"shape": [TRUTH["episode_ends"][-1], size, size, 3],
                             "dtype": "uint8"}
    ij = (np.arange(size) + 0.5) * 2 * half / size
    x, y = (-half + ij)[None, :], (half - ij)[:, None]
    hx, hy, _ = TRUTH["box"]["half_extents"]
    colours = {k: np.asarray(v, np.uint8) for k, v in TRUTH["colours_0_255"].items()}
    pixels = steps.get(keys.PIXELS)
    assert pixels.dtype == torch.uint8 and pixels.shape[1:] == (size, size, 3)
    for img, (cx, cy, _) in zip(pixels.numpy(), _centres(), strict=True):
        box = (np.abs(x - cx) <= hx) & (np.abs(y - cy) <= hy)
        np.testing.assert_array_equal(img, np.where(box[..., None], colours["box_top"],
                                                    colours["plane"]))


def test_xyz_buffer_has_no_colour_and_no_image(tmp_path):
    _, steps, arrays = _import(tmp_path, "xyz_box_slide.zarr")
    assert arrays["point_cloud"]["shape"][-1] == 3 and "img" not in arrays
    assert keys.POINT_RGB not in steps.keys()
    for td, centre in zip(steps, _centres(), strict=True):
        assert (_surfaces(td[keys.POINT_CLOUD].numpy(), centre) != "").all()
    with pytest.raises(RecordingError, match="xyz_box_slide.zarr has no data/img.*drop "
                                             "--store-pixels"):
        _import(tmp_path / "pixels", "xyz_box_slide.zarr", store_pixels=True)


def test_command_line_keeps_colours_and_images(tmp_path, capsys):
    from lift3d_rl.data.recordings import dp3_zarr as iz

    out = tmp_path / "a"
    assert iz.main([str(GOLDEN / "realrobot_box_slide.zarr"), "--out", str(out),
                    "--num-points", "32", "--store-pixels", "--color-scale", "255",
                    "--frame", "robot_base", "--val-episodes", "1"]) == 0
    assert "realrobot_box_slide [recorded, frame robot_base]" in capsys.readouterr().out
    ds = load_real_dataset(out)
    assert {keys.POINT_RGB, keys.PIXELS} <= set(ds.train.keys())
    assert ds.meta["source"]["color_scale"] == "255"
    out = tmp_path / "b"
    assert iz.main([str(GOLDEN / "realrobot_box_slide.zarr"), "--out", str(out),
                    "--num-points", "32", "--color-scale", "none"]) == 0
    assert keys.POINT_RGB not in load_real_dataset(out).train.keys()
