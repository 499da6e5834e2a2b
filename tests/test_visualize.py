"""``recipes/visualize.py``: a dataset episode as PNG sheet, MP4 and PLY clouds."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.config import BCConfig
from lift3d_rl.data.signature import dataset_dir
from lift3d_rl.data.storage import write_dataset
from lift3d_rl.data.view import export_episode, frame_steps, resolve_dataset
from lift3d_rl.viz import read_ply

REPO = Path(__file__).resolve().parents[1]
STEPS = 7


def _split(episodes: int, pixels: bool = True) -> TensorDict:
    g = torch.Generator().manual_seed(episodes)
    n = episodes * STEPS
    td = TensorDict({
        keys.POINT_CLOUD: torch.rand(n, 32, 3, generator=g),
        keys.ROBOT_STATE: torch.rand(n, 4, generator=g),
        keys.ACTION: torch.rand(n, 4, generator=g) * 2 - 1,
        keys.EPISODE: torch.arange(episodes).repeat_interleave(STEPS)[:, None],
        "next": {keys.SUCCESS: (torch.arange(n) % STEPS >= 5)[:, None]},
    }, batch_size=[n])
    if pixels:
        td[keys.PIXELS] = torch.randint(0, 255, (n, 24, 24, 3), dtype=torch.uint8, generator=g)
    return td


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    cfg = BCConfig()
    cfg.data.root = str(tmp_path / "demos")
    path = dataset_dir(cfg.env, cfg.data)
    write_dataset(path, {"train": _split(2), "val": _split(1, pixels=False)},
                  {"task": cfg.env.task, "camera": cfg.env.camera or "corner"})
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump(dataclasses.asdict(cfg)))
    return path


def test_episode_sheet_video_and_clouds(dataset: Path, tmp_path: Path):
    out = tmp_path / "viz"
    paths = export_episode(dataset, out, episode=1, frames=3)
    names = [p.name for p in paths]
    assert names == ["episode1.png", "episode1.mp4", "episode1_t000.ply", "episode1_t003.ply",
                     "episode1_t006.ply"]
    import imageio.v2 as imageio

    sheet = imageio.imread(out / "episode1.png")
    assert sheet.ndim == 3 and sheet.shape[0] > sheet.shape[1]  # 3 rows of frames + plot
    video = imageio.mimread(out / "episode1.mp4")
    assert len(video) == STEPS and video[0].shape == (24, 24 + 4 + 24, 3)
    train = TensorDict.load_memmap(dataset / "train")
    ep1 = train[train[keys.EPISODE].reshape(-1) == 1]
    for t in (0, 3, 6):
        pts, _ = read_ply(out / f"episode1_t{t:03d}.ply")
        assert np.array_equal(pts, ep1[keys.POINT_CLOUD][t].numpy())  # that step's cloud


def test_split_run_dir_and_cli(dataset: Path, tmp_path: Path, capsys):
    assert resolve_dataset(dataset / "val") == (dataset, "val")
    assert resolve_dataset(tmp_path / "run") == (dataset, "train")  # what the run trained on
    spec = importlib.util.spec_from_file_location("visualize", REPO / "recipes" / "visualize.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "o"
    assert mod.main([str(dataset / "val"), "--out", str(out), "--no-video"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert sorted(p.suffix for p in out.iterdir()) == [".ply"] * 4 + [".png"]  # no pixels
    assert mod.main([str(dataset), "--episode", "9"]) == 2
    assert "no episode 9" in capsys.readouterr().err
    assert mod.main([str(tmp_path)]) == 2
    assert "neither a dataset" in capsys.readouterr().err


def test_load_episode_takes_a_str_path_as_a_path(dataset: Path):
    from lift3d_rl.data.view import load_episode

    by_str, by_path = load_episode(str(dataset), "train", 1), load_episode(dataset, "train", 1)
    assert by_str.batch_size == torch.Size([STEPS])
    assert torch.equal(by_str[keys.POINT_CLOUD], by_path[keys.POINT_CLOUD])
    assert set(by_str[keys.EPISODE].reshape(-1).tolist()) == {1}
    with pytest.raises(ValueError, match=r"has no split 'test'"):
        load_episode(str(dataset), "test", 0)


def test_rerun_app_ids_are_entry_names():
    """Rerun renames (and warns about) an id with '/' or '.': ours have neither."""
    import re

    from lift3d_rl.data.view import rerun_app_id

    app_id = rerun_app_id("data/demos/button-press_corner_1.5cm", "val", 2)
    assert re.fullmatch(r"[A-Za-z0-9_-]+", app_id), app_id
    assert app_id == "lift3d_rl-button-press_corner_1-5cm-val-episode2"


def test_bad_episode_names_the_ones_there_are(dataset: Path, tmp_path: Path):
    with pytest.raises(ValueError, match=r"no episode 9 .* episodes: 0..1 \(2\)"):
        export_episode(dataset, tmp_path / "x", episode=9)
    with pytest.raises(ValueError, match=r"has no split 'test'"):
        export_episode(dataset, tmp_path / "x", split="test")


def test_rerun_is_optional(dataset: Path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "rerun", None)  # as if not installed (the dev extra has it)
    from lift3d_rl.data.view import log_rerun

    with pytest.raises(ImportError, match=r"lift3d_rl\[viz\]"):
        log_rerun(dataset)


def test_frame_steps_are_even_and_cover_the_episode():
    assert frame_steps(7, 3) == [0, 3, 6]
    assert frame_steps(2, 4) == [0, 1]
    assert frame_steps(10, 1) == [0]
