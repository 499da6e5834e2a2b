"""Storage layer on hand-made demo TensorDicts: round trip, atomic replace, checksums."""

from __future__ import annotations

import json

import pytest
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.config import DataConfig, EnvConfig
from lift3d_rl.data import storage
from lift3d_rl.data.signature import dataset_dir


def make_demo_td(n_episodes: int = 2, T: int = 5, n_points: int = 64, image: int = 8) -> TensorDict:
    """Flat demo steps with every stored key, including optional depth and pixels."""
    g = torch.Generator().manual_seed(n_episodes * 1000 + T)
    n = n_episodes * T
    td = TensorDict(
        {
            keys.PRIVILEGED_STATE: torch.randn(n, 39, generator=g),
            keys.ROBOT_STATE: torch.rand(n, 4, generator=g),
            keys.POINT_CLOUD: torch.randn(n, n_points, 3, generator=g),
            keys.NUM_VALID_POINTS: torch.full((n, 1), n_points),
            keys.DEPTH: torch.rand(n, image, image, generator=g),
            keys.PIXELS: torch.randint(
                0, 256, (n, image, image, 3), generator=g, dtype=torch.uint8
            ),
            keys.ACTION: torch.rand(n, 4, generator=g) * 2 - 1,
            keys.EPISODE: torch.arange(n_episodes).repeat_interleave(T).unsqueeze(-1),
            keys.STEP: torch.arange(T).repeat(n_episodes).unsqueeze(-1),
            keys.SEED: torch.arange(n_episodes).repeat_interleave(T).unsqueeze(-1),
            "next": {
                "reward": torch.randn(n, 1, generator=g),
                "done": torch.zeros(n, 1, dtype=torch.bool),
                keys.SUCCESS: torch.rand(n, 1, generator=g) > 0.5,
            },
        },
        batch_size=[n],
    )
    td["next", "done"][T - 1 :: T] = True
    return td


def test_round_trip_preserves_every_tensor(tmp_path):
    train, val = make_demo_td(3, 5), make_demo_td(1, 5)
    path = storage.write_dataset(tmp_path / "ds", {"train": train, "val": val}, {"task": "x"})
    meta = storage.read_metadata(path)
    assert meta["task"] == "x" and meta["complete"] is True
    assert meta["format_version"] == storage.FORMAT_VERSION
    for name, ref in (("train", train), ("val", val)):
        loaded = storage.load_split_dir(path, name)
        assert set(loaded.keys(True, True)) == set(ref.keys(True, True))
        for key in ref.keys(True, True):
            assert loaded.get(key).dtype == ref.get(key).dtype, key
            assert torch.equal(loaded.get(key), ref.get(key)), key
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp dir left


def test_rewrite_replaces_old_dataset_atomically(tmp_path):
    path = storage.write_dataset(tmp_path / "ds", {"train": make_demo_td(2)}, {"v": 1})
    storage.write_dataset(path, {"train": make_demo_td(4)}, {"v": 2})
    assert storage.read_metadata(path)["v"] == 2
    assert storage.load_split_dir(path, "train").shape == (20,)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_checksums_cover_every_file(tmp_path):
    path = storage.write_dataset(tmp_path / "ds", {"train": make_demo_td()}, {})
    files = json.loads((path / storage.METADATA_FILE).read_text())["files"]
    on_disk = {p.relative_to(path).as_posix() for p in path.rglob("*") if p.is_file()}
    assert set(files) == on_disk - {storage.METADATA_FILE}
    assert "train/next/success.memmap" in files


def test_truncated_tensor_file_is_detected_without_hashing(tmp_path):
    env_cfg, data_cfg = EnvConfig(), DataConfig(root=str(tmp_path))
    meta = {"env": storage.env_signature(env_cfg), "data": storage.data_signature(data_cfg)}
    path = storage.write_dataset(
        dataset_dir(env_cfg, data_cfg), {"train": make_demo_td()}, meta
    )
    storage.check_dataset(path, env_cfg, data_cfg, verify=False)
    victim = path / "train" / f"{keys.POINT_CLOUD}.memmap"
    victim.write_bytes(victim.read_bytes()[:100])
    with pytest.raises(storage.DatasetCorruptedError, match="file sizes.*point_cloud"):
        storage.check_dataset(path, env_cfg, data_cfg, verify=False)


def test_unknown_split_name_rejected(tmp_path):
    with pytest.raises(ValueError, match="expected a subset of"):
        storage.write_dataset(tmp_path / "ds", {"test": make_demo_td()}, {})
    assert not (tmp_path / "ds").exists()


def test_env_signature_ignores_runtime_only_fields():
    base = storage.env_signature(EnvConfig())
    runtime = EnvConfig(device="cuda", terminate_on_success=True, render_rgb=True, fast_rgb=False)
    assert storage.env_signature(runtime) == base
    assert storage.env_signature(
        EnvConfig(point_rgb=True, fast_rgb=False)
    ) != storage.env_signature(EnvConfig(point_rgb=True))
    for change in ({"task": "reach"}, {"num_points": 512}, {"crop_high": [0.6, 1.0, 1.0]}):
        assert storage.env_signature(EnvConfig(**change)) != base, change
