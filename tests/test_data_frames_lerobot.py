"""The LeRobot importer on small datasets written here in the v2.1 and v3.0 layouts."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from lift3d_rl import keys
from lift3d_rl.config import FramesConfig
from lift3d_rl.data.frames.sources import ensure_frames
from lift3d_rl.data.frames.store import load_frames
from lift3d_rl.data.storage import DatasetError

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

H, W, FPS = 48, 64, 10
LENGTHS = (20, 15, 18)
TASKS = ["pick up the red block", "open the drawer"]
RGB, DEPTH = "observation.images.front", "observation.images.depth"


def _gray(g: int) -> int:
    return 40 + 4 * g  # the RGB of global frame g: uniform grey (frames 4 grey levels apart)


def _write_video(path, values):
    import imageio_ffmpeg

    path.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio_ffmpeg.write_frames(str(path), (W, H), fps=FPS, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=16,
                                         output_params=["-qp", "0"])
    writer.send(None)
    for v in values:
        writer.send(np.full((H, W, 3), v, dtype=np.uint8))
    writer.close()


def _png(array: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    return buf.getvalue()


def _info(version: str, data_path: str, video_path: str | None, features: dict) -> dict:
    base = {"timestamp": {"dtype": "float32", "shape": [1]},
            "frame_index": {"dtype": "int64", "shape": [1]},
            "episode_index": {"dtype": "int64", "shape": [1]},
            "task_index": {"dtype": "int64", "shape": [1]}}
    return {"codebase_version": version, "fps": FPS, "chunks_size": 1000,
            "total_episodes": len(LENGTHS), "data_path": data_path, "video_path": video_path,
            "features": {**features, **base}}


def write_v3(root):
    """v3.0: every episode in one parquet and one mp4; RGB video, depth as float32 arrays."""
    starts = np.cumsum((0, *LENGTHS))
    g = np.arange(starts[-1])
    ep = np.repeat(np.arange(len(LENGTHS)), LENGTHS)
    fi = np.concatenate([np.arange(n) for n in LENGTHS])
    depth = [np.full((H, W, 1), 1.0 + 0.01 * i, dtype=np.float32).tolist() for i in g]
    (root / "data/chunk-000").mkdir(parents=True)
    pq.write_table(pa.table({"timestamp": (fi / FPS).astype(np.float32), "frame_index": fi,
                             "episode_index": ep, "index": g, "task_index": ep % 2,
                             DEPTH: depth}), root / "data/chunk-000/file-000.parquet")
    _write_video(root / f"videos/{RGB}/chunk-000/file-000.mp4", [_gray(i) for i in g])
    v = f"videos/{RGB}/"
    episodes = {"episode_index": list(range(len(LENGTHS))), "length": list(LENGTHS),
                "data/chunk_index": [0] * 3, "data/file_index": [0] * 3,
                v + "chunk_index": [0] * 3, v + "file_index": [0] * 3,
                v + "from_timestamp": [float(s) / FPS for s in starts[:-1]],
                v + "to_timestamp": [float(s) / FPS for s in starts[1:]]}
    (root / "meta/episodes/chunk-000").mkdir(parents=True)
    pq.write_table(pa.table(episodes), root / "meta/episodes/chunk-000/file-000.parquet")
    pq.write_table(pa.table({"task_index": [0, 1], "__index_level_0__": TASKS}),
                   root / "meta/tasks.parquet")
    features = {RGB: {"dtype": "video", "shape": [H, W, 3],
                      "info": {"video.pix_fmt": "yuv420p", "video.codec": "h264"}},
                DEPTH: {"dtype": "float32", "shape": [H, W, 1]}}
    info = _info("v3.0", "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
                 "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4", features)
    (root / "meta/info.json").write_text(json.dumps(info))
    return root


def write_v21(root):
    """v2.1: one parquet per episode, RGB PNG images, depth as 16-bit PNG in millimetres."""
    g = 0
    for e, n in enumerate(LENGTHS):
        rgb = [{"bytes": _png(np.full((H, W, 3), _gray(g + i), np.uint8)), "path": None}
               for i in range(n)]
        depth = [{"bytes": _png(np.full((H, W), 500 + 10 * (g + i), np.uint16)), "path": None}
                 for i in range(n)]
        path = root / f"data/chunk-000/episode_{e:06d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.table({"timestamp": np.arange(n, dtype=np.float32) / FPS,
                                 "frame_index": np.arange(n), "episode_index": np.full(n, e),
                                 "task_index": np.full(n, e % 2), RGB: rgb, DEPTH: depth}), path)
        g += n
    (root / "meta").mkdir(parents=True, exist_ok=True)
    (root / "meta/tasks.jsonl").write_text(
        "\n".join(json.dumps({"task_index": i, "task": t}) for i, t in enumerate(TASKS)))
    (root / "meta/episodes.jsonl").write_text("\n".join(
        json.dumps({"episode_index": e, "tasks": [TASKS[e % 2]], "length": n})
        for e, n in enumerate(LENGTHS)))
    features = {RGB: {"dtype": "image", "shape": [H, W, 3]},
                DEPTH: {"dtype": "image", "shape": [H, W, 1]}}
    info = _info("v2.1", "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
                 None, features)
    (root / "meta/info.json").write_text(json.dumps(info))
    return root


def _check(frames_path, depth_of_global):
    starts = np.cumsum((0, *LENGTHS))
    total = 0
    for split in ("train", "val"):
        fs = load_frames(frames_path, split)
        d = fs.data
        assert d.get(keys.PIXELS).shape[1:] == (32, 32, 3)
        assert d.get(keys.DEPTH).shape[1:] == (32, 32)
        ep, fi = d.get(keys.EPISODE).flatten(), d.get(keys.FRAME_INDEX).flatten()
        glob = torch.tensor(starts)[ep] + fi
        pixels = d.get(keys.PIXELS).float().mean((1, 2, 3))
        expected = torch.tensor([_gray(int(i)) for i in glob], dtype=torch.float32)
        assert (pixels - expected).abs().max() < 1.5  # the decoded frame is the right one
        torch.testing.assert_close(d.get(keys.DEPTH).mean((1, 2)),
                                   depth_of_global(glob.double()).float())
        assert fs.texts() == [TASKS[int(e) % 2] for e in ep]
        for e in ep.unique():  # one frame in every block of 4
            idx = fi[ep == e]
            assert len(idx) == -(-LENGTHS[int(e)] // 4)
            assert ((idx // 4) == torch.arange(len(idx))).all()
        total += len(fs)
    assert len(load_frames(frames_path, "val").data.get(keys.EPISODE).unique()) == 1
    return total


def _cfg(tmp_path, src, **kw) -> FramesConfig:
    return FramesConfig(source="lerobot", path=str(src), root=str(tmp_path / "frames"),
                        image_size=32, every=4, val_fraction=0.34, **kw)


def test_v3_layout_with_video_and_array_depth(tmp_path):
    src = write_v3(tmp_path / "ds_v3")
    path = ensure_frames(_cfg(tmp_path, src, rgb_key=RGB, depth_key=DEPTH), progress=False)
    assert _check(path, lambda g: 1.0 + 0.01 * g) == sum(-(-n // 4) for n in LENGTHS)
    meta = json.loads((path / "metadata.json").read_text())
    assert meta["source"] == "lerobot" and meta["lerobot_version"] == "v3.0"


def test_v21_layout_with_png_images_and_millimetre_depth(tmp_path):
    src = write_v21(tmp_path / "ds_v21")
    cfg = _cfg(tmp_path, src, depth_scale=0.001)  # keys found by name: one RGB, one depth
    path = ensure_frames(cfg, progress=False)
    _check(path, lambda g: (500 + 10 * g) / 1000)
    assert ensure_frames(cfg, progress=False) == path  # converted once, then reused


def test_importer_errors_name_the_fix(tmp_path):
    with pytest.raises(DatasetError, match="no meta/info.json"):
        ensure_frames(_cfg(tmp_path, tmp_path), progress=False)
    src = write_v3(tmp_path / "ds")
    info = json.loads((src / "meta/info.json").read_text())
    info["features"]["observation.images.wrist"] = dict(info["features"][RGB])
    (src / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match="frames.rgb_key"):
        ensure_frames(_cfg(tmp_path, src), progress=False)
    with pytest.raises(DatasetError, match="no feature 'nope'"):
        ensure_frames(_cfg(tmp_path, src, rgb_key="nope"), progress=False)


def test_command_line_converter(tmp_path, capsys):
    from lift3d_rl.data.frames.lerobot import main

    src = write_v21(tmp_path / "ds")
    assert main([str(src), "--root", str(tmp_path / "f"), "--depth-scale", "0.001",
                 "--every", "4", "--image-size", "32", "--val-fraction", "0.34"]) == 0
    out = Path(capsys.readouterr().out.strip())  # the result: the converted dataset's path
    assert out.parent == tmp_path / "f"
    assert len(load_frames(out, "train")) + len(load_frames(out, "val")) == 14
