"""Stage-1 frame datasets: round trip, checks, sub-sampling, and MetaWorld rendering."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.data.frames.store import (
    block_sample,
    check_frames,
    load_frames,
    resize_depth,
    resize_rgb,
    write_frames,
)
from lift3d_rl.data.storage import DatasetCorruptedError, DatasetMismatchError


def _blob(n: int, size: int) -> torch.Tensor:
    """An object in the top-left ninth of each frame."""
    mask = torch.zeros(n, size, size, dtype=torch.bool)
    mask[:, : size // 3, : size // 3] = True
    return mask


def make_frames(n: int = 6, size: int = 32, seed: int = 0, tasks: int = 2) -> TensorDict:
    """Random frames with every key of the format."""
    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        keys.PIXELS: torch.randint(0, 256, (n, size, size, 3), dtype=torch.uint8, generator=g),
        keys.DEPTH: 0.3 + 2 * torch.rand(n, size, size, generator=g),
        keys.AFFORDANCE: _blob(n, size),
        keys.TASK_INDEX: torch.arange(n).remainder(tasks).reshape(n, 1),
        keys.EPISODE: torch.zeros(n, 1, dtype=torch.long),
        keys.FRAME_INDEX: torch.arange(n).reshape(n, 1),
    }, batch_size=[n])


def test_round_trip_keeps_every_tensor_and_the_texts(tmp_path):
    train, val = make_frames(6), make_frames(3, seed=1)
    path = write_frames(tmp_path / "f", {"train": train, "val": val}, tasks=["a cup", "a box"],
                        source="test", signature={"k": 1})
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp dirs left
    meta = check_frames(path, {"k": 1})
    assert meta["splits"] == {"train": {"frames": 6}, "val": {"frames": 3}}
    assert meta["depth_units"] == "m" and meta["image_size"] == [32, 32]
    loaded = load_frames(path, "train")
    assert (loaded.data == train).all()
    assert loaded.texts() == ["a cup", "a box"] * 3
    assert loaded.texts(torch.tensor([1])) == ["a box"]
    assert len(load_frames(path, "val")) == 3


def test_corruption_mismatch_and_bad_input_are_caught(tmp_path):
    path = write_frames(tmp_path / "f", {"train": make_frames()}, tasks=["a", "b"],
                        source="test", signature={"k": 1})
    with pytest.raises(DatasetMismatchError, match="k: dataset has 1, requested 2"):
        check_frames(path, {"k": 2})
    depth_file = next(p for p in (path / "train").rglob("*.memmap") if "depth" in p.name)
    raw = bytearray(depth_file.read_bytes())
    raw[10] ^= 0xFF
    depth_file.write_bytes(bytes(raw))
    with pytest.raises(DatasetCorruptedError, match="checksums"):
        load_frames(path)
    bad = make_frames()
    bad.set(keys.DEPTH, bad.get(keys.DEPTH).double())
    with pytest.raises(ValueError, match="float32 metres"):
        write_frames(tmp_path / "g", {"train": bad}, tasks=["a", "b"], source="t", signature={})
    with pytest.raises(ValueError, match="out of range"):
        write_frames(tmp_path / "g", {"train": make_frames()}, tasks=["a"], source="t",
                     signature={})
    assert not (tmp_path / "g").exists()


def test_block_sample_keeps_one_random_frame_per_block():
    idx = block_sample(200, 9, np.random.default_rng(0))
    assert len(idx) == 23 and (np.diff(idx) > 0).all()
    assert ((idx // 9) == np.arange(23)).all()  # one inside each block of 9
    assert (block_sample(200, 9, np.random.default_rng(0)) == idx).all()
    assert not (block_sample(200, 9, np.random.default_rng(1)) == idx).all()
    assert (block_sample(5, 1, np.random.default_rng(0)) == np.arange(5)).all()


def test_resize_crops_to_the_centre_and_keeps_depth_values():
    rgb = torch.zeros(1, 40, 60, 3, dtype=torch.uint8)
    rgb[:, :, 10:50] = 200  # the centre 40x40 square
    assert (resize_rgb(rgb, 20) == 200).all()
    depth = torch.tensor([[[1.0, 1.0, 5.0, 5.0]] * 4])  # (1, 4, 4)
    small = resize_depth(depth, 2)
    assert set(small.unique().tolist()) == {1.0, 5.0}  # nearest: no invented 3.0 m


@pytest.mark.mujoco
def test_rendered_frames_mask_the_task_objects_and_the_gripper():
    import mujoco

    from lift3d_rl.data.frames.sim import SceneRenderer, affordance_bodies
    from lift3d_rl.envs import MetaWorldGym, make_raw_metaworld
    from lift3d_rl.envs.cameras import camera_from_mujoco

    raw = make_raw_metaworld("button-press", seed=0)
    MetaWorldGym(raw).reset(seed=3)
    model, data = raw.model, raw.data
    flags = affordance_bodies(model)
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in np.flatnonzero(flags)}
    assert {"hand", "rightpad", "leftpad", "button", "buttonbox"} <= names
    assert not names & {"tablelink", "right_l0", "right_l3", "base", "world"}
    renderer = SceneRenderer(model, data, "corner", 96)
    try:
        rgb, depth, mask = renderer.render()
    finally:
        renderer.close()
    assert rgb.shape == (96, 96, 3) and rgb.std() > 10 and depth.dtype == np.float32
    assert 0.005 < mask.mean() < 0.4
    cam = camera_from_mujoco(model, data, "corner", 96, 96)
    points = (cam.rays_world() * depth.reshape(1, -1)).T + np.asarray(cam.position)
    geoms = np.flatnonzero(flags[model.geom_bodyid])  # distance to each geom's bounding sphere
    near = (np.linalg.norm(points[:, None] - data.geom_xpos[geoms][None], axis=-1)
            - model.geom_rbound[geoms][None]).min(1)
    assert near[mask.reshape(-1)].max() < 0.01  # every mask pixel lies on those bodies
    hand = data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "rightpad")]
    closest = np.linalg.norm(points - hand, axis=1).argmin()
    assert mask.reshape(-1)[closest]  # the pixel nearest the finger pad is masked
    table = (np.abs(points[:, 2]) < 0.003) & (near > 0.03)
    assert table.sum() > 100 and not mask.reshape(-1)[table].any()


@pytest.mark.mujoco
def test_sim_frames_are_built_once_with_texts_and_seeds(tmp_path):
    from lift3d_rl.config import FramesConfig
    from lift3d_rl.data.frames.sim import task_descriptions
    from lift3d_rl.data.frames.sources import ensure_frames

    cfg = FramesConfig(root=str(tmp_path), tasks=["reach"], cameras=["corner2"], image_size=64,
                       every=20, train_episodes=1, val_episodes=1, max_steps=40)
    path = ensure_frames(cfg, progress=False)
    train, val = load_frames(path, "train"), load_frames(path, "val")
    assert len(train) == len(val) == 2  # 40 steps, 1 in 20, one camera
    assert train.texts() == [task_descriptions()["reach"]] * 2
    assert train.data.get(keys.SEED).flatten().tolist() == [cfg.seed_start] * 2
    assert val.data.get(keys.SEED).flatten().tolist() == [cfg.val_seed_start] * 2
    assert (train.data.get(keys.FRAME_INDEX).flatten() // 20).tolist() == [0, 1]
    mtime = (path / "metadata.json").stat().st_mtime_ns
    assert ensure_frames(cfg, progress=False) == path  # cached: not rendered again
    assert (path / "metadata.json").stat().st_mtime_ns == mtime


@pytest.mark.parametrize("over, match", [
    ({"val_seed_start": 200_001}, "overlap"),
    ({"cameras": ["front"]}, "frames.cameras"),
    ({"tasks": ["fly"]}, "frames.tasks"),
    ({"every": 0}, "frames.every"),
])
def test_bad_sim_frame_settings_name_the_option(tmp_path, over, match):
    from lift3d_rl.config import FramesConfig
    from lift3d_rl.data.frames.sources import ensure_frames

    cfg = FramesConfig(**{"root": str(tmp_path), "tasks": ["reach"], "train_episodes": 2, **over})
    with pytest.raises(ValueError, match=match):
        ensure_frames(cfg, progress=False)
    with pytest.raises(ValueError, match="frames.source"):
        ensure_frames(FramesConfig(source="oxe"))
