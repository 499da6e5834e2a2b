"""The recording importers under hostile input: one test per fault, named after it.

Read this file as the list. The promises: **nothing lost** (``--out`` never replaces the
recording, its neighbours or anything that is not a dataset of ours, and nothing is left
half-written), **nothing silent** (metadata that disagrees with the data, a task index
without a task, clouds in millimetres, impossible option values are refused), **bounded
memory** (peak memory does not grow with episode length) and **clear errors** (the
episode, frame, camera, file and the importer's own option are named; a user error on the
command line is one ``error:`` line with exit status 2).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import torch
from real_scene import one_camera, render
from test_data_import_real import _episodes, _settings, _write_dp3

from lift3d_rl import disk
from lift3d_rl.cameras import CameraRig
from lift3d_rl.data.lerobot import recordings as lr
from lift3d_rl.data.lerobot.depth import quantize_depth
from lift3d_rl.data.lerobot.recordings import import_lerobot
from lift3d_rl.data.lerobot.writer import write_lerobot
from lift3d_rl.data.recordings import (
    ImportSettings,
    RecordedEpisode,
    RecordingError,
    import_episodes,
    load_real_dataset,
)
from lift3d_rl.data.recordings import dp3_zarr as iz
from lift3d_rl.data.recordings import importer as real_import
from lift3d_rl.data.recordings.actions import ActionLayout
from lift3d_rl.data.recordings.dp3_zarr import import_zarr
from lift3d_rl.data.storage import DatasetError
from lift3d_rl.disk import DiskFullError

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
zarr = pytest.importorskip("zarr")


def _tree(root: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every file under ``root`` (byte-for-byte snapshot)."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def rec(tmp_path) -> Path:
    """A small LeRobot v2.1 recording (PNG depth) with its calibration inside."""
    cal = one_camera()
    return write_lerobot(tmp_path / "rec", _episodes(cal, (3, 3)), cal, depth_format="png",
                        version="v2.1")


def _no_temp_left(parent: Path) -> None:
    assert not [p for p in parent.iterdir() if ".tmp-" in p.name]


# --- lost: --out never replaces the recording or anything that is not ours ----------------

@pytest.mark.parametrize("where", ["same", "inside", "containing", "symlink"])
def test_out_overlapping_the_lerobot_recording_is_refused_even_with_overwrite(tmp_path, rec,
                                                                             where):
    (tmp_path / "neighbour.txt").write_text("my notes")
    out = {"same": rec, "inside": rec / "imported", "containing": tmp_path,
           "symlink": tmp_path / "link"}[where]
    if where == "symlink":
        out.symlink_to(rec, target_is_directory=True)
    before, notes = _tree(rec), _tree(tmp_path)
    how = {"same": "is", "inside": "is inside", "containing": "contains", "symlink": "is"}[where]
    with pytest.raises(DatasetError, match=f"--out .* {how} the recording being imported"):
        import_lerobot(rec, out, _settings(), overwrite=True)
    assert _tree(rec) == before and _tree(tmp_path) == notes  # byte for byte
    assert (tmp_path / "neighbour.txt").read_text() == "my notes"


@pytest.mark.parametrize("where", ["same", "inside", "containing"])
def test_out_overlapping_the_zarr_buffer_is_refused_even_with_overwrite(tmp_path, where):
    src, _ = _write_dp3(tmp_path / "d" / "buf.zarr", 2)
    out = {"same": src, "inside": src / "out", "containing": tmp_path / "d"}[where]
    before = _tree(tmp_path)
    with pytest.raises(DatasetError, match="--out .* the recording being imported"):
        import_zarr(src, out, ImportSettings(num_points=32), overwrite=True)
    assert _tree(tmp_path) == before


def test_overwrite_never_replaces_a_folder_that_is_not_our_dataset(tmp_path, rec):
    thesis = tmp_path / "thesis"
    (thesis / "chapters").mkdir(parents=True)
    (thesis / "chapters" / "1.tex").write_text("\\chapter{Intro}")
    (thesis / "metadata.json").write_text('{"title": "my thesis"}')  # not ours either
    before = _tree(thesis)
    with pytest.raises(DatasetError, match="not a dataset written by lift3d_rl.*nothing was "
                                           "deleted"):
        import_lerobot(rec, thesis, _settings(), overwrite=True)
    assert _tree(thesis) == before
    a_file = tmp_path / "results.csv"
    a_file.write_text("1,2\n")
    with pytest.raises(DatasetError, match="is a file, not a dataset directory"):
        import_lerobot(rec, a_file, _settings(), overwrite=True)
    assert a_file.read_text() == "1,2\n"
    _no_temp_left(tmp_path)


def test_overwrite_replaces_our_dataset_and_an_empty_folder(tmp_path, rec):
    out = import_lerobot(rec, tmp_path / "out", _settings(num_points=32))
    import_lerobot(rec, out, _settings(num_points=16), overwrite=True)
    assert load_real_dataset(out).meta["num_points"] == 16
    (tmp_path / "empty").mkdir()
    import_lerobot(rec, tmp_path / "empty", _settings(num_points=16), overwrite=True)
    assert load_real_dataset(tmp_path / "empty").meta["num_points"] == 16


def test_the_free_space_error_names_out(tmp_path, rec, monkeypatch):
    monkeypatch.setattr(disk, "free_bytes", lambda _path: 0)
    with pytest.raises(DiskFullError, match="point --out at another disk") as err:
        import_lerobot(rec, tmp_path / "out", _settings())
    assert "data.root" not in str(err.value)
    assert not (tmp_path / "out").exists()
    _no_temp_left(tmp_path)


def test_the_command_line_refuses_out_equal_to_the_recording_in_one_line(rec, capsys):
    before = _tree(rec)
    status = lr.main([str(rec), "--out", str(rec), "--overwrite", "--num-points", "32"])
    err = capsys.readouterr().err
    assert status == 2 and "Traceback" not in err
    assert err.startswith("error: --out") and err.count("\n") == 1
    assert _tree(rec) == before


# --- memory: the peak does not grow with the episode's length -----------------------------

def _peak_numpy_bytes(tmp_path: Path, frames: int, name: str) -> int:
    cal = one_camera()
    c = cal.cameras[0]
    depth = np.repeat(quantize_depth(render(c), c.depth_scale)[None], frames, 0)
    act = np.zeros((frames, 4))
    ep = RecordedEpisode(index=0, source="mem", action=act, depth={c.name: depth})
    settings = ImportSettings(num_points=32, val_episodes=0, crop_low=[-0.5, -0.5, 0.01],
                              crop_high=[0.5, 0.5, 0.5])
    tracemalloc.start()
    try:
        import_episodes([ep], tmp_path / name, settings, calibration=cal, source={})
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_import_memory_does_not_grow_with_episode_length(tmp_path, monkeypatch):
    """numpy's allocations (traced) peak at one block of frames, whatever the length: ten
    times the frames add less than a tenth of the long episode's metric depth."""
    c = one_camera().cameras[0]
    monkeypatch.setattr(real_import, "BLOCK_BYTES", 8 * c.height * c.width * 8, raising=False)
    short = _peak_numpy_bytes(tmp_path, 60, "short")
    long = _peak_numpy_bytes(tmp_path, 600, "long")
    long_metres = 600 * c.height * c.width * 4  # what holding the episode whole takes
    assert long - short < long_metres / 10, (short, long, long_metres)


@pytest.mark.parametrize("fmt", ["v2.1 png", "v2.1 video", "v3.0 video", "v3.0 array",
                                 "zarr depth"])
def test_an_import_in_blocks_of_two_frames_equals_the_import_in_one_block(tmp_path, fmt,
                                                                          monkeypatch):
    cal = one_camera()
    eps = _episodes(cal, (5, 7))
    if fmt == "zarr depth":
        src, _ = _write_dp3(tmp_path / "buf.zarr", 2, (5, 7),
                            depth=np.concatenate([e.depth["front"] for e in eps]))
        cal, settings = _metric(cal), _settings(actions=ActionLayout(), val_episodes=0)

        def run(out):
            return import_zarr(src, out, settings, calibration=cal)
    else:
        version, depth_format = fmt.split()
        src = write_lerobot(tmp_path / "rec", eps, cal, version=version,
                            depth_format=depth_format)

        def run(out):
            return import_lerobot(src, out, _settings(val_episodes=0, store_depth=True))
    whole = load_real_dataset(run(tmp_path / "whole")).train
    c = cal.cameras[0]
    monkeypatch.setattr(real_import, "BLOCK_BYTES", 2 * c.height * c.width * 12)
    blocks = load_real_dataset(run(tmp_path / "blocks")).train
    assert whole.batch_size == blocks.batch_size == (12,)
    for key in whole.keys(True, True):
        assert torch.equal(whole.get(key), blocks.get(key)), key


# --- silent: metadata against data, tasks, units, impossible options ----------------------

def test_episode_length_in_the_metadata_disagreeing_with_the_parquet_is_refused(tmp_path, rec):
    meta = rec / "meta" / "episodes.jsonl"
    rows = [json.loads(line) for line in meta.read_text().splitlines()]
    rows[1]["length"] = 9
    meta.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    with pytest.raises(RecordingError, match=r"episode 1: meta/episodes.jsonl says 9 frames but "
                                             r"data/chunk-000/episode_000001.parquet holds 3"):
        import_lerobot(rec, tmp_path / "out", _settings())
    assert not (tmp_path / "out").exists()


def test_a_truncated_parquet_is_refused_naming_it(tmp_path, rec):
    f = rec / "data/chunk-000/episode_000001.parquet"
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    with pytest.raises(DatasetError, match=r"episode_000001.parquet \(episode 1\) cannot be read "
                                           r"as parquet.*truncated or corrupt"):
        import_lerobot(rec, tmp_path / "out", _settings())
    assert not (tmp_path / "out").exists()


def test_a_task_index_missing_from_the_tasks_file_is_refused(tmp_path, rec):
    (rec / "meta" / "tasks.jsonl").write_text(json.dumps({"task_index": 5, "task": "x"}) + "\n")
    with pytest.raises(RecordingError, match=r"episode 0: task_index \[0\] of .* is not in "
                                             r"meta/tasks.jsonl \(task indices \[5\]\)"):
        import_lerobot(rec, tmp_path / "out", _settings())


def test_dp3_clouds_in_millimetres_are_refused_and_import_with_cloud_scale(tmp_path):
    src, cloud = _write_dp3(tmp_path / "buf.zarr", 2)
    g = zarr.open_group(str(src), mode="r+")
    mm = cloud.copy()
    mm[..., :3] = mm[..., :3] * 1000 + np.array([400.0, 0, 300])  # a rig ~0.5 m away, in mm
    g["data/point_cloud"][:] = mm
    with pytest.raises(RecordingError,
                       match=r"median [\d.]+ m from the origin.*--cloud-scale 0.001"):
        import_zarr(src, tmp_path / "out", ImportSettings(num_points=32))
    out = import_zarr(src, tmp_path / "out", ImportSettings(num_points=32, val_episodes=0),
                      cloud_scale=0.001)
    pts = load_real_dataset(out).train.get("point_cloud").reshape(-1, 3).numpy()
    assert np.all(np.abs(pts - [0.4, 0, 0.3]) < 0.31)  # metres again


@pytest.mark.parametrize("args, option", [
    (["--position-scale", "0"], "--position-scale"), (["--position-scale", "-1"],
                                                      "--position-scale"),
    (["--val-episodes", "-1"], "--val-episodes"), (["--val-fraction", "-0.5"], "--val-fraction"),
    (["--val-fraction", "2.0"], "--val-fraction"), (["--num-points", "0"], "--num-points"),
])
def test_impossible_option_values_are_refused_by_the_command_line(tmp_path, rec, capsys, args,
                                                                  option):
    with pytest.raises(SystemExit) as exit_:
        lr.main([str(rec), "--out", str(tmp_path / "out"), *args])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and f"argument {option}: must be" in err
    assert not (tmp_path / "out").exists()


def test_cloud_scale_zero_is_refused_by_the_zarr_command_line(tmp_path, capsys):
    src, _ = _write_dp3(tmp_path / "buf.zarr", 2)
    with pytest.raises(SystemExit) as exit_:
        iz.main([str(src), "--out", str(tmp_path / "out"), "--cloud-scale", "0"])
    assert exit_.value.code == 2 and "argument --cloud-scale: must be > 0" in \
        capsys.readouterr().err


# --- unclear: an empty cloud names the episode, frame, camera, option and cause -----------

def _metric(cal: CameraRig) -> CameraRig:
    return CameraRig(tuple(dataclasses.replace(c, depth_scale=1.0) for c in cal.cameras))


def test_a_crop_box_missing_the_scene_names_episode_frame_and_the_crop_options(tmp_path):
    cal = _metric(one_camera())
    eps = _episodes(cal, (3,))
    with pytest.raises(RecordingError) as err:
        import_episodes(eps, tmp_path / "out", _settings(crop_low=[2, 2, 2], crop_high=[3, 3, 3],
                                                         val_episodes=0),
                        calibration=cal, source={})
    msg = str(err.value)
    assert "episode 0" in msg and "frame 0" in msg and "'front'" in msg
    assert "--crop-low/--crop-high" in msg and "EnvConfig" not in msg
    assert "points span x [-" in msg and "crop box is [2, 2, 2] .. [3, 3, 3]" in msg
    assert not (tmp_path / "out").exists()


def test_an_all_zero_frame_is_named_as_the_cause(tmp_path):
    cal = _metric(one_camera())
    eps = _episodes(cal, (5,))
    eps[0].depth["front"][3] = 0.0
    with pytest.raises(RecordingError, match=r"episode 0 .*frame 3 has no point.*camera "
                                             r"'front': its depth is all 0/NaN"):
        import_episodes(eps, tmp_path / "out", _settings(val_episodes=0), calibration=cal,
                        source={})


def test_a_camera_pose_in_millimetres_is_named_as_the_cause(tmp_path):
    cal = _metric(one_camera())
    c = cal.cameras[0]
    pose = c.camera_to_world.copy()
    pose[:3, 3] *= 1000
    eps = _episodes(cal, (3,))
    mm = CameraRig((dataclasses.replace(c, camera_to_world=pose),))
    with pytest.raises(RecordingError, match="frame 0 .*1000 from the origin: a translation in "
                                             "millimetres"):
        import_episodes(eps, tmp_path / "out", _settings(val_episodes=0), calibration=mm,
                        source={})


def test_eight_bit_depth_is_named_as_the_cause(tmp_path):
    cal = one_camera()
    c = cal.cameras[0]
    eps = _episodes(cal, (3,))
    eps[0].depth["front"] = np.clip(eps[0].depth["front"] * 250, 0, 255).astype(np.uint8)
    with pytest.raises(RecordingError, match=f"camera {c.name!r}: depth looks 8-bit"):
        import_episodes(eps, tmp_path / "out", _settings(val_episodes=0), calibration=cal,
                        source={})


def test_a_recorded_cloud_outside_the_crop_names_the_frame_and_options(tmp_path):
    src, _ = _write_dp3(tmp_path / "buf.zarr", 2)
    with pytest.raises(RecordingError, match=r"buf.zarr episode 0 .*frame 0 has no point inside "
                                             r"the crop box: its points span .*--crop-low"):
        import_zarr(src, tmp_path / "out", ImportSettings(num_points=32, crop_low=[5, 5, 5],
                                                          crop_high=[6, 6, 6]))


# --- unclear: raw library errors become errors naming the file and field ------------------

def test_a_missing_parquet_is_named(tmp_path, rec):
    (rec / "data/chunk-000/episode_000001.parquet").unlink()
    with pytest.raises(DatasetError, match=r"episode_000001.parquet \(episode 1\) is missing"):
        import_lerobot(rec, tmp_path / "out", _settings())


def test_a_missing_tasks_file_is_named(tmp_path, rec):
    (rec / "meta" / "tasks.jsonl").unlink()
    with pytest.raises(DatasetError, match=r"meta/tasks.jsonl cannot be read"):
        import_lerobot(rec, tmp_path / "out", _settings())


def test_a_depth_column_missing_from_the_parquet_is_named(tmp_path, rec):
    f = rec / "data/chunk-000/episode_000000.parquet"
    table = pq.read_table(f)
    pq.write_table(table.drop_columns(["observation.images.front_depth"]), f)
    with pytest.raises(DatasetError, match=r"episode_000000.parquet \(episode 0\) has no column "
                                           r"\['observation.images.front_depth'\]"):
        import_lerobot(rec, tmp_path / "out", _settings())


def _replace_image(path: Path, row: int, blob: bytes) -> None:
    table = pq.read_table(path)
    key = "observation.images.front_depth"
    values = table.column(key).to_pylist()
    values[row] = {"bytes": blob, "path": None}
    i = table.schema.get_field_index(key)
    pq.write_table(table.set_column(i, key, pa.array(values, type=table.schema.field(key).type)),
                   path)


def test_a_garbage_png_is_named_with_episode_frame_and_feature(tmp_path, rec):
    _replace_image(rec / "data/chunk-000/episode_000001.parquet", 2, b"not a png at all")
    with pytest.raises(RecordingError, match=r"episode 1: frames 0..2 of feature "
                                             r"'observation.images.front_depth' \(.*episode_000001"
                                             r".parquet\) cannot be decoded"):
        import_lerobot(rec, tmp_path / "out", _settings())
    assert not (tmp_path / "out").exists()


def test_a_wrongly_sized_png_is_named(tmp_path, rec):
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.full((10, 12), 800, np.uint16)).save(buf, format="PNG")
    _replace_image(rec / "data/chunk-000/episode_000000.parquet", 1, buf.getvalue())
    with pytest.raises(RecordingError, match=r"episode 0: frames 0..2 of feature "
                                             r"'observation.images.front_depth' .*differently "
                                             r"sized image"):
        import_lerobot(rec, tmp_path / "out", _settings())


def test_an_empty_episode_is_named(tmp_path, rec):
    f = rec / "data/chunk-000/episode_000001.parquet"
    pq.write_table(pq.read_table(f).slice(0, 0), f)
    with pytest.raises(RecordingError, match=r"episode 1: .*episode_000001.parquet holds no "
                                             r"frame of episode 1 \(an empty episode\)"):
        import_lerobot(rec, tmp_path / "out", _settings())


def test_a_missing_depth_video_is_named(tmp_path):
    cal = one_camera()
    rec = write_lerobot(tmp_path / "rec", _episodes(cal, (3, 3)), cal, depth_format="video",
                        version="v2.1")
    video = rec / "videos/chunk-000/observation.images.front_depth/episode_000001.mp4"
    video.unlink()
    with pytest.raises(RecordingError, match=r"episode 1: frames 0..\d of feature "
                                             r"'observation.images.front_depth' \(the episode's "
                                             r"video"):
        import_lerobot(rec, tmp_path / "out", _settings())


def test_episode_ends_not_1d_and_two_channel_clouds_are_named(tmp_path):
    src, _ = _write_dp3(tmp_path / "a.zarr", 2)
    g = zarr.open_group(str(src), mode="r+")
    ends = g["meta/episode_ends"][:]
    del g["meta/episode_ends"]
    g.create_array("meta/episode_ends", data=ends[:, None])
    with pytest.raises(RecordingError, match=r"a.zarr/meta/episode_ends has shape \(3, 1\); it "
                                             r"must be 1-D"):
        import_zarr(src, tmp_path / "out", ImportSettings(num_points=32))
    src, _ = _write_dp3(tmp_path / "b.zarr", 2, channels=2)
    with pytest.raises(RecordingError, match=r"b.zarr/data/point_cloud has shape \(18, 300, 2\)"
                                             r"; DP3 clouds are \(T, P, 3\) xyz"):
        import_zarr(src, tmp_path / "out", ImportSettings(num_points=32))


def test_a_user_error_on_the_command_line_is_one_line_without_traceback(tmp_path, rec, capsys):
    (rec / "meta" / "calibration.yaml").unlink()
    status = lr.main([str(rec), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2 and err.startswith("error: ") and err.count("\n") == 1
    assert "--calibration" in err and "Traceback" not in err


# --- a dataset= that is no imported dataset: say what it is, never advise deleting it ----

def test_training_on_a_raw_lerobot_recording_says_to_import_it(rec):
    with pytest.raises(DatasetError, match=r"raw LeRobot recording.*python -m "
                                           r"lift3d_rl.data.lerobot.recordings") as err:
        load_real_dataset(rec)
    assert "delete" not in str(err.value).lower()


def test_training_on_a_run_directory_says_what_it_is(tmp_path):
    run = tmp_path / "runs" / "r1"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text("dataset: data/real/x\n")
    with pytest.raises(DatasetError, match="is a training run directory") as err:
        load_real_dataset(run)
    assert "delete" not in str(err.value).lower()
    assert (run / "config.yaml").exists()


def test_an_incomplete_imported_dataset_is_reimported_not_deleted(tmp_path, rec):
    out = import_lerobot(rec, tmp_path / "out", _settings())
    meta = json.loads((out / "metadata.json").read_text())
    (out / "metadata.json").write_text(json.dumps({**meta, "complete": False}))
    with pytest.raises(DatasetError, match="not marked complete; import the recording again.*"
                                           "--overwrite") as err:
        load_real_dataset(out)
    assert "delete" not in str(err.value).lower()
    assert os.path.isdir(out)
