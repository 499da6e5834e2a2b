"""``recipes/visualize.py --rerun`` / ``--rerun-save``: the recording holds the episode.

The recording is written to an ``.rrd`` file and read back with rerun's own reader, so the
clouds, images and actions logged are compared with the dataset's values. ``--rerun``
(spawn a viewer) is run with the viewer swapped for the same file sink: no window here.
"""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest
import yaml
from test_visualize import REPO, STEPS, _split

from lift3d_rl import keys
from lift3d_rl.config import BCConfig
from lift3d_rl.data.signature import dataset_dir
from lift3d_rl.data.storage import write_dataset

rr = pytest.importorskip("rerun", reason="the viz extra (rerun-sdk) is not installed")
chunk = pytest.importorskip("rerun.chunk", reason="this rerun-sdk has no RRD reader")


@pytest.fixture
def dataset(tmp_path):
    cfg = BCConfig()
    cfg.data.root = str(tmp_path / "demos")
    path = write_dataset(dataset_dir(cfg.env, cfg.data),
                         {"train": _split(2), "val": _split(1, pixels=False)},
                         {"task": cfg.env.task, "camera": "corner"})
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.yaml").write_text(yaml.safe_dump(dataclasses.asdict(cfg)))
    return path


def _recipe():
    spec = importlib.util.spec_from_file_location("visualize", REPO / "recipes" / "visualize.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _read(path) -> dict[str, dict[str, list]]:
    """``{entity: {column: values}}`` of a recording file, via rerun's reader."""
    out: dict[str, dict[str, list]] = {}
    for ch in chunk.RrdReader(str(path)).stream():
        batch = ch.to_record_batch()
        cols = out.setdefault(str(ch.entity_path), {})
        for name in batch.schema.names:
            if name != "step" and ":" not in name:  # row ids, log times
                continue
            cols.setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


def _check(recording: dict, td) -> None:
    clouds = td[keys.POINT_CLOUD].numpy()
    points = recording["/world/point_cloud"]
    assert points["step"] == list(range(STEPS))
    np.testing.assert_allclose(np.asarray(points["Points3D:positions"]), clouds, rtol=1e-6)
    action = td[keys.ACTION].numpy()
    for i in range(action.shape[1]):
        logged = recording[f"/action/{i}"]
        scalars = [v[0] if isinstance(v, list) else v for v in
                   next(c for n, c in logged.items() if "scalar" in n.lower())]
        np.testing.assert_allclose(scalars, action[:, i], rtol=1e-6)


def test_rerun_save_writes_the_episode_to_a_recording(dataset, tmp_path):
    from lift3d_rl.data.view import load_episode

    out = tmp_path / "ep1.rrd"
    assert _recipe().main([str(dataset), "--episode", "1", "--rerun-save", str(out)]) == 0
    rr.disconnect()  # flush the file sink
    recording = _read(out)
    td = load_episode(dataset, "train", 1)
    _check(recording, td)
    assert "/camera/image" in recording  # the train split stores pixels


def test_rerun_viewer_path_logs_the_same_episode(dataset, tmp_path, monkeypatch):
    from lift3d_rl.data.view import load_episode

    out, spawned, app_ids = tmp_path / "viewer.rrd", [], []
    real_init = rr.init

    def init_without_window(app_id, *, spawn=False, **kw):
        spawned.append(spawn)
        app_ids.append(app_id)
        real_init(app_id, spawn=False, **kw)
        rr.save(str(out))  # what the viewer would have received

    monkeypatch.setattr(rr, "init", init_without_window)
    run_dir = tmp_path / "run"  # a run directory resolves to the dataset it trained on
    assert _recipe().main([str(run_dir), "--split", "val", "--rerun"]) == 0
    rr.disconnect()
    assert spawned == [True]
    assert app_ids == [f"lift3d_rl-{dataset.name}-val-episode0"]  # no '/': rerun warns on it
    recording = _read(out)
    _check(recording, load_episode(dataset, "val", 0))
    assert "/camera/image" not in recording  # the val split has no pixels
