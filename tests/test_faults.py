"""The faults lift3d_rl promises to survive: one test each, named after the fault.

Read this file as the list. Each test provokes one hostile-but-realistic input or failure
and asserts the promise: **nothing lost** (results, checkpoints and datasets on disk stay
intact, no half-written file is left) and **nothing silently wrong** (one clear error that
names the option or file and the fix, raised before any expensive work). Run-directory
faults (a finished run dir reused, ``overwrite=true``, ``resume=auto``, a directory locked
by a live run) are in ``test_training_rundir.py``; the ones added here are the races.

Tests that need a real full or read-only filesystem mount a small tmpfs (root only) and
are skipped elsewhere; each has a patched-writer twin that runs everywhere.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import math
import multiprocessing
import os
import shlex
import struct
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from test_data_collect import collect, configs
from test_training_rundir import QUICK, TOYS
from test_training_toys import tiny_bc_config, toy_policy_factory

from lift3d_rl import disk, geometry, keys, weights
from lift3d_rl.checks import ConfigError
from lift3d_rl.config import EnvConfig, EvalRunConfig
from lift3d_rl.data import DatasetMismatchError, load_split, storage
from lift3d_rl.disk import DiskFullError
from lift3d_rl.envs.transforms import CropBox, FarthestPointSample, NormalizePointCloud
from lift3d_rl.runs import RunDir
from lift3d_rl.runs import checkpoint as ckpt
from lift3d_rl.training import claim_run_dir, train
from lift3d_rl.training.checks import check_bc_config
from lift3d_rl.training.evaluate_checkpoint import evaluate_checkpoint
from lift3d_rl.training.logger import read_metrics_csv
from lift3d_rl.weights import (
    CheckpointCorruptedError,
    CheckpointMismatchError,
    NonFiniteWeightsError,
    payload_digest,
)


class ExpensiveWorkStarted(AssertionError):
    """Raised by a factory that a refused run must never reach."""


def _never(*_a, **_k):
    raise ExpensiveWorkStarted("demo collection / evaluation started before the error")


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> RunDir:
    """A finished toy BC run (``last.pt``, ``best.pt``, ``metrics.csv``, ``summary.json``)."""
    cfg = tiny_bc_config(tmp_path_factory.mktemp("finished"), **QUICK)
    train(cfg, **TOYS)
    return RunDir(cfg.run_dir)


def _copy_run(run: RunDir, dest: Path) -> RunDir:
    import shutil

    shutil.copytree(run.root, dest, ignore=shutil.ignore_patterns(".lock"))
    return RunDir(dest)


def _saved_linear(path: Path) -> dict:
    """Save a small model's checkpoint (step 1) at ``path``; returns the save arguments."""
    model = torch.nn.Linear(3, 2)
    kw = dict(model=model, optimizer=torch.optim.Adam(model.parameters()), scheduler=None,
              config={})
    ckpt.save_checkpoint(path, counters={"step": 1}, **kw)
    return kw


def _flip_tensor_byte(path: Path, record: str = "/data/0") -> None:
    """Flip an exponent bit of a float32 in a zip record (default: the model's first weight).

    torch stores each tensor as an uncompressed zip record ``<archive>/data/<k>``, numbered
    in pickling order (the payload's first entry with tensors is ``model``), and the
    structure as ``<archive>/data.pkl``.
    """
    with zipfile.ZipFile(path) as z:
        info = next(i for i in z.infolist() if i.filename.endswith(record))
    raw = bytearray(path.read_bytes())
    header = raw[info.header_offset + 26 : info.header_offset + 30]
    name_len, extra_len = struct.unpack("<HH", header)
    start = info.header_offset + 30 + name_len + extra_len
    raw[start + (info.file_size // 8) * 4 + 3] ^= 0x40  # high byte of a little-endian float32
    path.write_bytes(bytes(raw))


@contextlib.contextmanager
def _tmpfs(where: Path, size: str = "2m", ro: bool = False):
    """Mount a small tmpfs at ``where`` (skips the test when mounting is not allowed)."""
    where.mkdir(parents=True, exist_ok=True)
    opts = f"size={size}" + (",ro" if ro else "")
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)],
                              capture_output=True, check=False)
    except FileNotFoundError:
        pytest.skip("no mount command")
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {done.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


# ---------------------------------------------------------------------- checkpoints
def test_flipped_bytes_in_weights_are_refused_by_evaluation(finished_run, tmp_path):
    run = _copy_run(finished_run, tmp_path / "run")
    before = torch.load(run.best, weights_only=True)["model"]
    _flip_tensor_byte(run.best)
    after = torch.load(run.best, weights_only=True)["model"]  # torch loads it without a word
    assert not torch.equal(next(iter(before.values())), next(iter(after.values())))
    cfg = EvalRunConfig(checkpoint=str(run.best), output=str(tmp_path / "e.json"))
    with pytest.raises(CheckpointCorruptedError, match=r"best\.pt is corrupted.*sha256.*last\.pt"):
        evaluate_checkpoint(cfg, env_factory=_never, policy_factory=toy_policy_factory)
    assert not (tmp_path / "e.json").exists()


def test_flipped_bytes_in_last_pt_refuse_resume_before_any_work(finished_run, tmp_path):
    run = _copy_run(finished_run, tmp_path / "run")
    _flip_tensor_byte(run.last)
    cfg = tiny_bc_config(tmp_path, **QUICK)
    cfg.resume, cfg.optim.max_steps = str(run.root), 4
    with pytest.raises(CheckpointCorruptedError, match=r"last\.pt.*best\.pt.*overwrite=true"):
        train(cfg, env_factory=_never, policy_factory=toy_policy_factory, data_factory=_never)


def _flip_pickled_string_byte(path: Path) -> None:
    """Flip a bit of the first string stored past the middle of the pickled structure.

    (A byte at a fixed offset can land on a pickle memo index that nothing reads back, and
    then the loaded object is unchanged; a string's character always changes the content.)
    """
    import pickletools

    with zipfile.ZipFile(path) as z:
        info = next(i for i in z.infolist() if i.filename.endswith("/data.pkl"))
        data = z.read(info)
    pos = next(p for op, arg, p in pickletools.genops(data)
               if p > len(data) // 2 and op.name == "BINUNICODE" and arg)
    raw = bytearray(path.read_bytes())
    name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26:
                                                   info.header_offset + 30])
    raw[info.header_offset + 30 + name_len + extra_len + pos + 5] ^= 0x40  # opcode + length
    path.write_bytes(bytes(raw))


def test_flipped_byte_in_the_checkpoint_structure_is_refused(finished_run, tmp_path):
    run = _copy_run(finished_run, tmp_path / "run")
    _flip_pickled_string_byte(run.last)
    with pytest.raises(CheckpointCorruptedError, match=r"last\.pt is corrupted"):
        ckpt.load_checkpoint(run.last)


def test_evaluating_a_run_directory_without_best_names_its_checkpoints(finished_run, tmp_path):
    root = tmp_path / "r"
    import shutil

    shutil.copytree(finished_run.root, root, ignore=shutil.ignore_patterns(".lock", "best.pt"))
    cfg = EvalRunConfig(checkpoint=str(root), output=str(tmp_path / "e.json"))
    with pytest.raises(ConfigError, match=r"a directory without checkpoints/best\.pt.*last\.pt"):
        evaluate_checkpoint(cfg, env_factory=_never, policy_factory=_never)


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty"])
def test_truncated_or_garbage_checkpoint_gives_one_clear_error(finished_run, tmp_path, damage):
    path = tmp_path / "checkpoints" / "last.pt"
    path.parent.mkdir()
    data = finished_run.last.read_bytes()
    path.write_bytes({"truncated": data[: len(data) // 2], "garbage": os.urandom(4096),
                      "empty": b""}[damage])
    with pytest.raises(CheckpointCorruptedError, match=r"last\.pt is corrupted \(unreadable"):
        ckpt.load_checkpoint(path)


def test_nonfinite_weights_in_a_checkpoint_are_refused(finished_run, tmp_path):
    payload = torch.load(finished_run.best, weights_only=True)
    first = next(iter(payload["model"]))
    payload["model"][first] = torch.full_like(payload["model"][first], float("nan"))
    payload["integrity"] = {"algorithm": "sha256", "digest": payload_digest(payload)}
    torch.save(payload, tmp_path / "nan.pt")  # a valid digest: only the values are wrong
    with pytest.raises(CheckpointCorruptedError, match=rf"NaN/inf.*{first}"):
        ckpt.load_checkpoint(tmp_path / "nan.pt")


def test_saving_nonfinite_weights_keeps_the_previous_checkpoint(tmp_path):
    path = tmp_path / "last.pt"
    kw = _saved_linear(path)
    good = path.read_bytes()
    with torch.no_grad():
        kw["model"].weight[0, 0] = float("inf")
    with pytest.raises(NonFiniteWeightsError, match=r"weight.*previous last\.pt is unchanged"):
        ckpt.save_checkpoint(path, counters={"step": 2}, **kw)
    assert path.read_bytes() == good and sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]


def test_encoder_checkpoint_of_ours_is_verified(tmp_path):
    from lift3d_rl.models.backbones import build_backbone

    state = build_backbone("tiny").state_dict()
    path = tmp_path / "stage1.pt"
    ckpt.write_checkpoint({"format_version": ckpt.FORMAT_VERSION, "model": state}, path)
    build_backbone("tiny", checkpoint=path)  # intact: loads
    _flip_tensor_byte(path)
    with pytest.raises(CheckpointCorruptedError, match="stage1.pt is corrupted"):
        build_backbone("tiny", checkpoint=path)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(CheckpointCorruptedError, match="unreadable"):
        build_backbone("tiny", checkpoint=path)


def test_checkpoint_from_a_newer_format_is_named(finished_run, tmp_path):
    payload = torch.load(finished_run.last, weights_only=True)
    payload["format_version"] = ckpt.FORMAT_VERSION + 1
    torch.save(payload, tmp_path / "new.pt")
    with pytest.raises(CheckpointMismatchError, match="upgrade lift3d_rl"):
        ckpt.load_checkpoint(tmp_path / "new.pt")


def test_ctrl_c_during_checkpoint_save_leaves_the_previous_one(tmp_path, monkeypatch):
    path = tmp_path / "last.pt"
    kw = _saved_linear(path)

    def interrupted_save(obj, f):
        Path(f).write_bytes(b"PK\x03\x04 half")
        raise KeyboardInterrupt

    monkeypatch.setattr(ckpt.torch, "save", interrupted_save)
    with pytest.raises(KeyboardInterrupt):
        ckpt.save_checkpoint(path, counters={"step": 2}, **kw)
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]
    assert ckpt.load_checkpoint(path)["counters"]["step"] == 1


# ---------------------------------------------------------------------- full disks
def _plenty(monkeypatch):
    """Make the free-space pre-checks pass, so the write itself meets the full disk."""
    monkeypatch.setattr(disk, "free_bytes", lambda path: 1 << 40)


def test_dataset_larger_than_the_free_space_is_refused_before_writing(tmp_path, monkeypatch):
    env_cfg, data_cfg = configs(tmp_path)
    monkeypatch.setattr(disk, "free_bytes", lambda path: 3 * disk.MB)
    with pytest.raises(DiskFullError, match=r"need [\d.]+ MB \(\+ [\d.]+ MB margin\), 3\.0 MB "
                                            r"free on .*data\.root"):
        collect(env_cfg, data_cfg)
    assert not Path(data_cfg.root).exists() or not list(Path(data_cfg.root).iterdir())


def test_disk_filling_during_dataset_write_is_one_error(tmp_path, monkeypatch):
    env_cfg, data_cfg = configs(tmp_path)
    existing = collect(env_cfg, data_cfg)
    files = {p: p.read_bytes() for p in existing.rglob("*") if p.is_file()}
    _plenty(monkeypatch)

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(storage.os, "fsync", full)  # the patched writer: the disk fills up
    with pytest.raises(DiskFullError, match=r"filled up while writing dataset.*existing .* is "
                                            r"unchanged.*data\.root"):
        collect(env_cfg, data_cfg, overwrite=True)
    assert [p.name for p in Path(data_cfg.root).iterdir()] == [existing.name]  # no temp dir
    assert {p: p.read_bytes() for p in existing.rglob("*") if p.is_file()} == files


def test_full_tmpfs_during_dataset_write_raises_instead_of_sigbus(tmp_path, monkeypatch):
    with _tmpfs(tmp_path / "small") as root:
        splits = {"train": TensorDict(x=torch.ones(1024, 1024), batch_size=[1024])}  # 4 MB
        with pytest.raises(DiskFullError, match=r"need 4\.0 MB.*free on"):
            storage.write_dataset(root / "ds", splits, {})
        _plenty(monkeypatch)  # now the 2 MB disk really fills up (a memmap write: SIGBUS)
        with pytest.raises(DiskFullError, match="filled up while writing dataset ds"):
            storage.write_dataset(root / "ds", splits, {})
        assert list(root.iterdir()) == []


def test_checkpoint_save_on_a_full_disk_is_one_error_and_no_half_file(tmp_path, monkeypatch):
    path = tmp_path / "last.pt"
    kw = _saved_linear(path)
    monkeypatch.setattr(disk, "free_bytes", lambda p: 100_000)  # < the 1 MB margin
    with pytest.raises(DiskFullError, match=r"checkpoint last\.pt.*free on .*run_dir"):
        ckpt.save_checkpoint(path, counters={"step": 2}, **kw)

    def failing_save(obj, f):  # what torch.save says when the disk fills up mid-write
        Path(f).write_bytes(b"PK\x03\x04 half")
        raise RuntimeError("[enforce fail at inline_container.cc:626] . PytorchStreamWriter "
                           "failed writing file data/3: file write failed")

    monkeypatch.setattr(disk, "free_bytes", lambda p: 10)
    monkeypatch.setattr(weights, "check_free_space", lambda *a, **k: None)
    monkeypatch.setattr(ckpt.torch, "save", failing_save)
    with pytest.raises(DiskFullError, match=r"filled up.*previous last\.pt is intact"):
        ckpt.save_checkpoint(path, counters={"step": 2}, **kw)
    monkeypatch.undo()
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]
    assert ckpt.load_checkpoint(path)["counters"]["step"] == 1


def test_checkpoint_save_on_a_full_tmpfs(tmp_path, monkeypatch):
    with _tmpfs(tmp_path / "small") as root:
        model = torch.nn.Linear(128, 128)  # 66 KB of weights, 200 KB with Adam's state
        opt = torch.optim.Adam(model.parameters())
        model(torch.ones(1, 128)).sum().backward()
        opt.step()
        path = root / "last.pt"
        kw = dict(model=model, optimizer=opt, scheduler=None, config={})
        ckpt.save_checkpoint(path, counters={"step": 1}, **kw)
        (root / "filler").write_bytes(b"\0" * (disk.free_bytes(root) - 100_000))
        with pytest.raises(DiskFullError, match=r"checkpoint last\.pt.*free on"):
            ckpt.save_checkpoint(path, counters={"step": 2}, **kw)
        monkeypatch.setattr(weights, "check_free_space", lambda *a, **k: None)
        with pytest.raises(DiskFullError, match="filled up"):  # torch: "iostream error"
            ckpt.save_checkpoint(path, counters={"step": 2}, **kw)
        assert sorted(p.name for p in root.iterdir()) == ["filler", "last.pt"]
        assert ckpt.load_checkpoint(path)["counters"]["step"] == 1


def test_collection_that_cannot_fit_is_refused_before_any_episode(tmp_path, monkeypatch):
    from test_data_collect import goal_expert
    from test_data_collect import make_toy_env as make_collect_env

    from lift3d_rl.data import collect_demos

    env_cfg, data_cfg = configs(tmp_path, train_episodes=1000)
    env = make_collect_env()
    need = storage.split_nbytes(env.fake_tensordict().exclude("next"))  # bytes of one step
    monkeypatch.setattr(disk, "free_bytes", lambda p: need * env_cfg.max_episode_steps * 10)
    played = []
    expert = goal_expert()
    expert.register_forward_hook(lambda *a: played.append(1))
    with pytest.raises(DiskFullError, match="estimated from the env's specs"):
        collect_demos(env_cfg, data_cfg, env=env, expert=expert, progress=False)
    assert not played


# ---------------------------------------------------------------------- point clouds
def test_unit_sphere_normalisation_ignores_nan_rows():
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(2, 50, 3, generator=g) * 0.5 + torch.tensor([0.0, 0.5, 0.1])
    cropped = CropBox([-1, 0.6, -1], [1, 2, 2])(TensorDict({keys.POINT_CLOUD: pts}, [2]))
    cloud = cropped[keys.POINT_CLOUD]
    valid = ~cloud.isnan().any(-1)
    assert 0 < valid.sum() < valid.numel()
    out = NormalizePointCloud("unit_sphere")(cropped.clone())[keys.POINT_CLOUD]
    for b in range(2):
        expected = geometry.normalize_unit_sphere(cloud[b][valid[b]])
        torch.testing.assert_close(out[b][valid[b]], expected)
        assert out[b][~valid[b]].isnan().all()
    assert out[valid].norm(dim=-1).max() <= 1 + 1e-6


@pytest.mark.parametrize("corner", [[0.0, math.nan, 0.0], [-math.inf, 0.0, 0.0]])
def test_nonfinite_crop_corner_is_refused(corner):
    with pytest.raises(ValueError, match="corners must be finite"):
        CropBox(corner, [1.0, 1.0, 1.0])
    with pytest.raises(ConfigError, match=r"env\.crop_low=.*3 finite numbers"):
        check_bc_config(dataclasses.replace(tiny_bc_config(Path("/tmp")),
                                            env=EnvConfig(crop_low=corner)))


@pytest.mark.parametrize("valid_points", [16, 20, 31])
def test_fps_with_16_to_31_valid_points(valid_points):
    cloud = torch.full((64, 3), math.nan)
    cloud[:valid_points] = torch.rand(valid_points, 3, generator=torch.Generator().manual_seed(1))
    out = FarthestPointSample(16)(TensorDict({keys.POINT_CLOUD: cloud}))
    assert out[keys.NUM_VALID_POINTS].item() == valid_points
    picked = out[keys.POINT_CLOUD]
    assert picked.isfinite().all() and picked.unique(dim=0).shape[0] == 16


@pytest.mark.parametrize("method", ["bucket", "exact", "torch"])
def test_fps_with_coordinates_near_float_max(method):
    small = torch.rand(200, 3, generator=torch.Generator().manual_seed(2))
    huge = small * 2.0**126  # ~8.5e37: finite, but float32 squared distances overflow
    t = FarthestPointSample(32, method=method)
    ref = t(TensorDict({keys.POINT_CLOUD: small.clone()}))
    out = t(TensorDict({keys.POINT_CLOUD: huge}))
    assert out[keys.NUM_VALID_POINTS].item() == 200  # no row lost to an overflowing sum
    torch.testing.assert_close(out[keys.POINT_CLOUD], ref[keys.POINT_CLOUD] * 2.0**126)


def test_batched_cloud_with_zero_points_names_the_problem():
    with pytest.raises(ValueError, match="has no points"):
        FarthestPointSample(8)(TensorDict({keys.POINT_CLOUD: torch.zeros(2, 0, 3)}, [2]))


def test_unit_sphere_normalisation_of_zero_points_names_the_problem():
    with pytest.raises(ValueError, match="N >= 1"):
        geometry.normalize_unit_sphere(torch.zeros(0, 3))
    with pytest.raises(ValueError, match="N >= 1"):
        NormalizePointCloud("unit_sphere")(TensorDict({keys.POINT_CLOUD: torch.zeros(4, 0, 3)}))


# ---------------------------------------------------------------------- validation first
BAD_OPTIONS = [
    ("eval.episodes", 0, "eval.episodes=0: must be >= 1"),
    ("data.val_episodes", 0, "data.val_episodes=0: must be >= 1"),
    ("optim.schedule", "cosin", "optim.schedule='cosin': unknown; expected one of"),
    ("logger.backend", "tensorboard", "logger.backend='tensorboard': unknown"),
    ("eval.mode", "parallel", "eval.mode='parallel': unknown"),
    ("policy.encoder.name", "pointnet3", "policy.encoder.name='pointnet3': unknown"),
    ("policy.encoder.backbone", "vit_huge", "policy.encoder.backbone='vit_huge': unknown"),
    ("policy.encoder.update", "lorra", "policy.encoder.update='lorra': unknown"),
    ("policy.head.name", "transformer", "policy.head.name='transformer': unknown"),
    ("policy.encoder.checkpoint", "/no/such/w.pt", "policy.encoder.checkpoint=.*no such file"),
    ("env.image_size", 0, "env.image_size=0: must be >= 1"),
    ("optim.lr", 0.0, "optim.lr=0.0: must be a finite number > 0"),
    ("optim.warmup_fraction", 1.5, r"optim.warmup_fraction=1.5: must be in \[0, 1\)"),
    ("optim.batch_size", 10_000, "optim.batch_size=10000: larger than the training split"),
    ("data.min_success_steps", 500, "data.min_success_steps=500: more than the 20 steps"),
]


@pytest.mark.parametrize(("option", "value", "message"), BAD_OPTIONS,
                         ids=[o for o, _, _ in BAD_OPTIONS])
def test_bad_option_is_reported_before_any_work(tmp_path, option, value, message):
    cfg = tiny_bc_config(tmp_path, **{**QUICK, option: value})
    with pytest.raises(ConfigError, match=message):
        train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)
    assert not (tmp_path / "run").exists()  # not even the run directory was claimed


def test_every_bad_option_is_reported_at_once(tmp_path):
    cfg = tiny_bc_config(tmp_path, **{"eval.episodes": 0, "optim.schedule": "x",
                                      "logger.backend": "y"})
    with pytest.raises(ConfigError, match=r"3 invalid options[\s\S]*optim.schedule[\s\S]*"
                                          r"eval.episodes[\s\S]*logger.backend"):
        train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)


def test_device_without_cuda_is_reported_first(tmp_path):
    if torch.cuda.is_available():
        pytest.skip("CUDA is available here")
    cfg = tiny_bc_config(tmp_path, **QUICK, device="cuda")
    with pytest.raises(ConfigError, match="device='cuda': CUDA is not available"):
        train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)


@pytest.mark.parametrize("option", ["data.root", "run_dir"])
def test_unwritable_directory_is_reported_before_any_work(tmp_path, option):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    cfg = tiny_bc_config(tmp_path, **QUICK, **{option: str(blocker / "sub")})
    with pytest.raises(ConfigError, match=rf"{option}=.*a_file is a file, not a directory"):
        train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)


def test_read_only_mount_is_reported_before_any_work(tmp_path):
    with _tmpfs(tmp_path / "ro", ro=True) as ro:
        cfg = tiny_bc_config(tmp_path, **QUICK, run_dir=str(ro / "run"),
                             **{"data.root": str(ro / "demos")})
        with pytest.raises(ConfigError, match=r"run_dir=.*cannot write into.*Read-only"):
            train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)
        cfg.run_dir = str(tmp_path / "run")
        with pytest.raises(ConfigError, match=r"data\.root=.*cannot write into.*Read-only"):
            train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)


def test_a_complete_dataset_on_a_read_only_mount_is_usable(tmp_path):
    with _tmpfs(tmp_path / "shared", size="16m") as shared:
        env_cfg, data_cfg = configs(shared)
        collect(env_cfg, data_cfg)
        subprocess.run(["mount", "-o", "remount,ro", str(shared)], check=True)
        cfg = tiny_bc_config(tmp_path, **QUICK)
        cfg.env, cfg.data = env_cfg, dataclasses.replace(data_cfg, val_episodes=2)
        check_bc_config(cfg)  # nothing to write into data.root: not refused
        assert load_split(env_cfg, data_cfg).shape[0] == 3 * env_cfg.max_episode_steps


def test_evaluation_into_an_unwritable_dir_is_refused_before_playing(finished_run, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    cfg = EvalRunConfig(checkpoint=str(finished_run.best), output=str(blocker / "e.json"))
    with pytest.raises(ConfigError, match="output=.*not a directory"):
        evaluate_checkpoint(cfg, env_factory=_never, policy_factory=_never)
    cfg = EvalRunConfig(checkpoint=str(finished_run.best), output=str(tmp_path / "e.json"))
    cfg.eval.episodes = 0
    with pytest.raises(ConfigError, match="eval.episodes=0"):
        evaluate_checkpoint(cfg, env_factory=_never, policy_factory=_never)


def test_resume_compares_the_config_before_any_work(finished_run, tmp_path):
    run = _copy_run(finished_run, tmp_path / "run")
    cfg = tiny_bc_config(tmp_path, **QUICK)
    cfg.resume, cfg.optim.lr = str(run.root), 0.5
    with pytest.raises(CheckpointMismatchError, match=r"optim\.lr: checkpoint=0\.003 config=0\.5"):
        train(cfg, env_factory=_never, policy_factory=toy_policy_factory, data_factory=_never)


def test_resume_may_change_the_evaluation_protocol_and_says_so(finished_run, tmp_path, capsys):
    run = _copy_run(finished_run, tmp_path / "run")
    cfg = tiny_bc_config(tmp_path, **QUICK)
    cfg.resume, cfg.optim.max_steps, cfg.eval.episodes = str(run.root), 4, 2
    out = train(cfg, **TOYS)
    assert out["steps"] == 4 and out["eval_episodes"] == 2
    note = capsys.readouterr().out
    assert "eval.episodes: 1 -> 2" in note and "evaluation protocol changed" in note


# ---------------------------------------------------------------------- unclear errors
def test_dataset_mismatch_command_recollects_the_requested_dataset(tmp_path):
    from test_data_recipe import compose_cfg, load_recipe

    env_cfg, data_cfg = configs(tmp_path)
    collect(env_cfg, data_cfg)
    wanted = dataclasses.replace(env_cfg, crop_low=[-0.5, 0.3, 0.01], point_rgb=False,
                                 robot_state_indices=[0, 1, 2])
    with pytest.raises(DatasetMismatchError, match="fresh data.root") as err:
        load_split(wanted, data_cfg)
    command = str(err.value).split("(replacing it): ", 1)[1]
    args = shlex.split(command)
    assert args[:2] == ["python", "recipes/collect_metaworld.py"] and args[-1] == "overwrite=true"
    load_recipe()
    cfg = compose_cfg(args[2:])
    assert storage.env_signature(cfg.env) == storage.env_signature(wanted)
    assert storage.data_signature(cfg.data) == storage.data_signature(data_cfg)
    assert cfg.data.root == data_cfg.root and cfg.overwrite


def test_batch_larger_than_the_dataset_is_refused(tmp_path):
    from lift3d_rl.training import EpochSampler

    with pytest.raises(ValueError, match=r"optim.batch_size=64 is larger than the 40 training"):
        EpochSampler(40, 64, seed=0)
    cfg = tiny_bc_config(tmp_path, **{**QUICK, "optim.batch_size": 61})  # 3 x 20 = 60 steps
    with pytest.raises(ConfigError, match="optim.batch_size=61: larger than the training split"):
        train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)


def test_samples_per_second_counts_the_short_last_batch(tmp_path):
    cfg = tiny_bc_config(tmp_path, **{"eval.episodes": 1, "eval.videos": 0,
                                      "optim.batch_size": 25, "optim.epochs": 1})
    train(cfg, **TOYS)  # 60 samples: batches of 25, 25, 10
    (row,) = read_metrics_csv(RunDir(cfg.run_dir).metrics)
    samples = row["time/train_samples_per_s"] * row["time/epoch_s"]
    assert samples == pytest.approx(60, rel=1e-6)


def test_zero_image_size_names_the_option():
    from lift3d_rl.envs.transforms import MujocoDepthRender

    with pytest.raises(ValueError, match=r"env\.image_size.*height=0"):
        MujocoDepthRender("corner", 0)


# ---------------------------------------------------------------------- run-dir races
def test_a_default_dir_just_created_by_another_process_is_not_shared(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    root = tmp_path / "runs" / "e" / "same-microsecond"
    root.mkdir(parents=True)  # the other process's mkdir; its lock does not exist yet
    monkeypatch.setattr("lift3d_rl.training.claim.default_run_root", lambda name: root)
    run, mode = claim_run_dir(None, None, False, "e")
    try:
        assert mode == "fresh" and run.root == root.with_name("same-microsecond-1")
    finally:
        run.release()


def _claim_in_child(root: str, barrier, queue) -> None:
    import lift3d_rl.training.claim as claim

    claim.default_run_root = lambda name: Path(root)
    barrier.wait()
    try:
        run, _ = claim.claim_run_dir(None, None, False, "e")
        queue.put(str(run.root))
        barrier.wait()  # hold the lock until both have claimed
    except Exception as err:  # reported to the parent, which fails the test
        queue.put(f"error: {err}")
        barrier.abort()


def test_two_processes_starting_at_once_get_two_default_dirs(tmp_path):
    ctx = multiprocessing.get_context("fork")
    barrier, queue = ctx.Barrier(2, timeout=60), ctx.Queue()
    root = str(tmp_path / "runs" / "e" / "2026-01-01_00-00-00-000000")
    procs = [ctx.Process(target=_claim_in_child, args=(root, barrier, queue)) for _ in range(2)]
    for p in procs:
        p.start()
    got = sorted(queue.get(timeout=60) for _ in procs)
    for p in procs:
        p.join(timeout=60)
    assert got == [root, root + "-1"]


def test_demo_dataset_deleted_mid_run_does_not_break_training(tmp_path):
    import shutil

    env_cfg, data_cfg = configs(tmp_path)
    path = collect(env_cfg, data_cfg)
    td = load_split(env_cfg, data_cfg)  # what train() holds
    expected = td[keys.ACTION].clone()
    shutil.rmtree(path)
    torch.testing.assert_close(td[keys.ACTION], expected)  # in memory, not a memory map
    assert np.isfinite(td[keys.POINT_CLOUD].numpy()).all()


@pytest.mark.parametrize("preset", ["quickstart", "paper"])
def test_the_shipped_presets_pass_validation(preset, tmp_path):
    from test_recipe_bc import _compose

    from lift3d_rl.training.run import as_bc_config

    cfg = as_bc_config(_compose(preset, [f"data.root={tmp_path}/demos", "device=cpu"]))
    check_bc_config(cfg)  # the validation is not stricter than what the recipes ship


# ---------------------------------------------------------------------- hostile trial (2)
# Lost
@pytest.mark.parametrize("target", ["summary.json", "checkpoints/last.pt", "checkpoints/best.pt",
                                    "metrics.csv"])
def test_evaluation_output_never_replaces_an_existing_file(finished_run, tmp_path, target):
    run = _copy_run(finished_run, tmp_path / "run")
    victim = run.root / target
    before = victim.read_bytes()
    cfg = EvalRunConfig(checkpoint=str(run.best), output=str(victim))
    with pytest.raises(ConfigError, match="evaluation never replaces a file"):
        evaluate_checkpoint(cfg, env_factory=_never, policy_factory=_never)
    assert victim.read_bytes() == before


def test_evaluation_output_into_a_directory_writes_a_new_file_inside(finished_run, tmp_path):
    from test_training_toys import make_toy_env

    run = _copy_run(finished_run, tmp_path / "run")
    before = {p: p.read_bytes() for p in run.root.rglob("*") if p.is_file()}
    cfg = EvalRunConfig(checkpoint=str(run.best), output=str(run.root))
    cfg.eval.episodes, cfg.eval.videos = 1, 1
    first = evaluate_checkpoint(cfg, env_factory=make_toy_env, policy_factory=toy_policy_factory)
    second = evaluate_checkpoint(cfg, env_factory=make_toy_env, policy_factory=toy_policy_factory)
    assert first["output"] != second["output"]  # same second: a second name, not a replace
    for result in (first, second):
        out = Path(result["output"])
        assert out.parent == run.root and out.is_file() and out not in before
        assert all(Path(v).parent.parent == run.root / "videos" for v in result["videos"])
    assert {p: p.read_bytes() for p in before} == before


# Crash
def test_more_points_than_the_image_has_pixels_is_refused_before_any_work(tmp_path):
    cfg = tiny_bc_config(tmp_path, **QUICK, **{"env.num_points": 10_000_000,
                                               "env.image_size": 224})
    with pytest.raises(ConfigError, match=r"env.num_points=10000000: more than the 50176 pixels"):
        train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)
    assert not (tmp_path / "run").exists()
    from lift3d_rl.config import CollectConfig
    from lift3d_rl.data.checks import check_collect_config

    collect_cfg = CollectConfig(env=EnvConfig(num_points=5000, image_size=64))
    with pytest.raises(ConfigError, match="env.num_points=5000: more than the 4096 pixels"):
        check_collect_config(collect_cfg)


# Silent
@pytest.mark.parametrize("encoder", ["pointnet_lite", "pointnet", "pointnet2", "dp3_encoder"])
def test_encoder_checkpoint_for_an_encoder_that_never_reads_it_is_refused(tmp_path, encoder):
    from lift3d_rl.models.checks import CHECKPOINT_ENCODERS
    from lift3d_rl.models.encoders import ENCODERS

    assert set(ENCODERS) - set(CHECKPOINT_ENCODERS) == {"pointnet_lite", "pointnet",
                                                         "pointnet2", "dp3_encoder"}
    weights = tmp_path / "w.pt"
    torch.save({"w": torch.zeros(1)}, weights)
    cfg = tiny_bc_config(tmp_path, **QUICK, **{"policy.encoder.name": encoder,
                                               "policy.encoder.checkpoint": str(weights)})
    with pytest.raises(ConfigError, match=rf"policy.encoder.checkpoint=.*{encoder!r} encoder "
                                          "has no pretrained weights and never reads it"):
        train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)


def test_eval_seeds_overlapping_the_training_layouts_are_refused(tmp_path):
    cfg = tiny_bc_config(tmp_path, **QUICK, **{"eval.seed_start": 0})
    with pytest.raises(ConfigError, match=r"eval.seed_start=0: evaluation seeds 0..0 overlap "
                                          r"the training demonstrations' seeds 0..53"):
        train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)
    cfg.eval.seed_start = 54  # just past data.train_seed_start + episodes + max_retries
    check_bc_config(cfg)


def test_evaluating_a_checkpoint_on_its_training_layouts_warns(finished_run, tmp_path):
    from test_training_toys import make_toy_env

    cfg = EvalRunConfig(checkpoint=str(finished_run.best), output=str(tmp_path / "e.json"))
    cfg.eval.episodes, cfg.eval.videos, cfg.eval.seed_start = 1, 0, 1
    with pytest.warns(UserWarning, match=r"eval.seed_start=1: evaluation seeds 1..1 overlap"):
        evaluate_checkpoint(cfg, env_factory=make_toy_env, policy_factory=toy_policy_factory)


def test_visualizing_a_dataset_with_a_flipped_byte_is_refused(tmp_path, capsys):
    import importlib.util

    from test_visualize import REPO, _split

    from lift3d_rl.config import BCConfig
    from lift3d_rl.data.signature import dataset_dir
    from lift3d_rl.data.storage import DatasetCorruptedError, write_dataset
    from lift3d_rl.data.view import export_episode

    cfg = BCConfig()
    cfg.data.root = str(tmp_path / "demos")
    path = write_dataset(dataset_dir(cfg.env, cfg.data), {"train": _split(2), "val": _split(1)},
                         {"task": cfg.env.task})
    cloud = next(p for p in (path / "train").rglob("*.memmap") if "point_cloud" in p.name)
    raw = bytearray(cloud.read_bytes())
    raw[3] ^= 0x7F  # the exponent byte of the first coordinate: -8.7e37-like values
    cloud.write_bytes(bytes(raw))
    with pytest.raises(DatasetCorruptedError, match="fails its file checksums"):
        export_episode(path, tmp_path / "viz")
    spec = importlib.util.spec_from_file_location("visualize", REPO / "recipes" / "visualize.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main([str(path), "--out", str(tmp_path / "viz2"), "--no-video"]) == 2
    assert "fails its file checksums" in capsys.readouterr().err
    assert not (tmp_path / "viz").exists() and not (tmp_path / "viz2").exists()


def _loss_columns(run_dir) -> list[dict]:
    rows = read_metrics_csv(RunDir(run_dir).metrics)
    return [{k: v for k, v in r.items() if not k.startswith("time/") and "per_s" not in k}
            for r in rows]  # everything but wall-clock rates


@pytest.mark.parametrize("kill", ["mid_epoch", "before_evaluation"])
def test_metrics_after_kill_and_resume_equal_an_uninterrupted_run(tmp_path, monkeypatch, kill):
    from test_training_toys import make_toy_env, toy_data_factory

    from lift3d_rl.training.optim import GradientStep

    over = {"optim.epochs": 2, "eval.episodes": 1, "eval.num_envs": 1, "eval.videos": 0,
            "checkpoint_every_steps": 4}  # 8 steps per epoch: saves at 4 and at its end (8)
    straight = tiny_bc_config(tmp_path / "a", **over)
    train(straight, **TOYS)
    cut = tiny_bc_config(tmp_path / "b", **over)
    real_update, calls = GradientStep.__call__, {"evals": 0}

    def crash_at_step_6(self, batch, step):
        if step == 6:
            raise KeyboardInterrupt("simulated kill")
        return real_update(self, batch, step)

    def crash_at_first_evaluation(cfg, **kw):
        calls["evals"] += 1
        raise KeyboardInterrupt("simulated kill")

    if kill == "mid_epoch":
        monkeypatch.setattr(GradientStep, "__call__", crash_at_step_6)
        factories = TOYS
    else:
        factories = {**TOYS, "env_factory": crash_at_first_evaluation}
    with pytest.raises(KeyboardInterrupt):
        train(cut, **factories)
    monkeypatch.setattr(GradientStep, "__call__", real_update)
    counters = ckpt.load_checkpoint(RunDir(cut.run_dir).last)["counters"]
    if kill == "mid_epoch":
        assert counters["step_in_epoch"] == 4
    else:  # last.pt is saved before the evaluation: the epoch is done, its row pending
        assert counters["epoch"] == 1 and counters["step_in_epoch"] == 0
        assert counters["pending_row"] is not None
    cut.resume = cut.run_dir
    train(cut, env_factory=make_toy_env, policy_factory=toy_policy_factory,
          data_factory=toy_data_factory)
    assert _loss_columns(cut.run_dir) == _loss_columns(straight.run_dir)


def test_a_hand_edited_config_yaml_does_not_win_on_resume_and_is_kept(finished_run, tmp_path,
                                                                       capsys):
    import yaml

    run = _copy_run(finished_run, tmp_path / "run")
    edited = yaml.safe_load(run.config.read_text())
    edited["optim"]["lr"] = 0.5
    run.config.write_text(yaml.safe_dump(edited))
    cfg = tiny_bc_config(tmp_path, **QUICK)
    cfg.resume, cfg.optim.max_steps = str(run.root), 4
    assert train(cfg, **TOYS)["steps"] == 4
    note = capsys.readouterr().out
    assert "config.yaml was edited" in note and "optim.lr=0.5" in note
    assert "uses the command line's config" in note
    kept = run.root / "config.yaml.edited"
    assert yaml.safe_load(kept.read_text())["optim"]["lr"] == 0.5
    assert yaml.safe_load(run.config.read_text())["optim"]["lr"] == cfg.optim.lr


def test_an_unedited_config_yaml_gives_no_note_on_resume(finished_run, tmp_path, capsys):
    run = _copy_run(finished_run, tmp_path / "run")
    cfg = tiny_bc_config(tmp_path, **QUICK)
    cfg.resume, cfg.optim.max_steps = str(run.root), 3
    train(cfg, **TOYS)
    assert "was edited" not in capsys.readouterr().out
    assert not (run.root / "config.yaml.edited").exists()


def test_knn_larger_than_the_points_of_a_tokenizer_stage_is_refused(tmp_path):
    cfg = tiny_bc_config(tmp_path, **QUICK, **{
        "env.num_points": 64, "policy.encoder.num_tokens": 8, "policy.encoder.tokenizer_stages": 3,
        "policy.encoder.knn": 40})  # stage inputs: 64, 32, 16 points
    with pytest.raises(ConfigError, match=r"policy.encoder.knn=40: more than the 16 points "
                                          r"tokenizer stage 3 of 3"):
        train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)
    cfg.policy.encoder.knn = 16
    check_bc_config(cfg)


def test_resume_auto_in_a_copied_finished_run_checks_the_copy(finished_run, tmp_path, capsys):
    run = _copy_run(finished_run, tmp_path / "copy")
    cfg = tiny_bc_config(tmp_path, **QUICK)
    cfg.run_dir, cfg.resume = str(run.root), "auto"
    summary = train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)
    assert summary["run_dir"] == str(run.root)
    assert summary["copied_from"] == str(finished_run.root)
    assert "is a copy of" in capsys.readouterr().out
    _flip_tensor_byte(run.last)
    with pytest.raises(CheckpointCorruptedError, match=r"copy/checkpoints/last\.pt is corrupted"):
        train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)


# Unclear
@pytest.mark.parametrize("option", ["data.train_seed_start", "data.val_seed_start",
                                    "eval.seed_start"])
def test_negative_seed_start_names_the_option(tmp_path, option):
    cfg = tiny_bc_config(tmp_path, **QUICK, **{option: -5})
    with pytest.raises(ConfigError, match=rf"{option}=-5: must be >= 0"):
        train(cfg, env_factory=_never, policy_factory=_never, data_factory=_never)


def test_a_multitask_checkpoint_evaluates_on_one_of_its_tasks(tmp_path, capsys):
    from test_multitask import multi_cfg, task_data_factory
    from test_training_toys import make_toy_env

    cfg = multi_cfg(tmp_path, **{"optim.max_steps": 2, "optim.epochs": 1, "eval.videos": 0,
                                 "eval.episodes": 1})
    train(cfg, env_factory=make_toy_env, policy_factory=toy_policy_factory,
          data_factory=task_data_factory)
    ev = EvalRunConfig(checkpoint=str(cfg.run_dir), output=str(tmp_path / "e.json"))
    ev.env.task, ev.eval.episodes, ev.eval.videos = "reach", 1, 0
    result = evaluate_checkpoint(ev, env_factory=make_toy_env, policy_factory=toy_policy_factory)
    assert result["evaluated_on"]["task"] == "reach"
    assert "evaluating on metaworld/reach" in capsys.readouterr().out


@pytest.mark.parametrize("unwinding", [False, True])
def test_ctrl_c_during_training_says_how_to_resume(tmp_path, monkeypatch, capsys, unwinding):
    from lift3d_rl.training.optim import GradientStep

    real_update = GradientStep.__call__

    def interrupt_at_step_3(self, batch, step):
        if step == 3:
            if not unwinding:
                raise KeyboardInterrupt
            try:  # an error raised while unwinding from the interruption (a tensordict's)
                raise KeyboardInterrupt
            except KeyboardInterrupt:
                raise RuntimeError("Converting a tensordict to boolean value is not "
                                   "permitted") from None
        return real_update(self, batch, step)

    monkeypatch.setattr(GradientStep, "__call__", interrupt_at_step_3)
    cfg = tiny_bc_config(tmp_path, **{"eval.episodes": 1, "eval.videos": 0,
                                      "checkpoint_every_steps": 2})
    with pytest.raises(KeyboardInterrupt):
        train(cfg, **TOYS)
    err = capsys.readouterr().err
    assert f"interrupted; the last checkpoint is {RunDir(cfg.run_dir).last}" in err
    assert f"resume with: resume={RunDir(cfg.run_dir).root}" in err


def test_data_root_on_a_symlink_loop_is_refused_before_collection(tmp_path):
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    cfg = tiny_bc_config(tmp_path, **QUICK, **{"data.root": str(loop)})
    cfg.data.collect_if_missing = True
    with pytest.raises(ConfigError, match=r"data.root=.*loop is a symlink that does not resolve"):
        check_bc_config(cfg)


def test_recollect_command_under_a_non_ascii_root_parses_in_shell_and_hydra(tmp_path):
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from lift3d_rl.data.storage import collect_command

    env_cfg, data_cfg = configs(tmp_path)
    data_cfg.root = str(tmp_path / "démos, it's=1")
    argv = shlex.split(collect_command(env_cfg, data_cfg))[2:]
    parsed = {o.key_or_group: o.value() for o in OverridesParser.create().parse_overrides(argv)}
    assert parsed["data.root"] == data_cfg.root
    assert parsed["env.task"] == env_cfg.task


def _fake_stage1_run(root: Path) -> RunDir:
    """A stage-1 run's files: checkpoints with a PretrainConfig and an exported encoder."""
    from lift3d_rl.config import PretrainConfig

    run = RunDir(root)
    run.checkpoints.mkdir(parents=True)
    state = {"w": torch.zeros(2)}
    config = dataclasses.asdict(PretrainConfig())
    for name in ("last.pt", "best.pt"):
        ckpt.write_checkpoint({"format_version": ckpt.FORMAT_VERSION, "model": state,
                               "config": config, "counters": {"epoch": 1, "step": 1},
                               "optimizer": {}, "scheduler": None, "rng": {}},
                              run.checkpoints / name)
    ckpt.write_checkpoint({"format_version": ckpt.FORMAT_VERSION, "model": state,
                           "meta": {"format": "lift3d_rl.mae_encoder"}},
                          run.checkpoints / "encoder.pt")
    return run


@pytest.mark.parametrize("given", ["encoder.pt", "best.pt", "run_dir"])
def test_stage1_outputs_evaluated_name_the_option_that_takes_them(tmp_path, given):
    run = _fake_stage1_run(tmp_path / "mae")
    path = run.root if given == "run_dir" else run.checkpoints / given
    cfg = EvalRunConfig(checkpoint=str(path), output=str(tmp_path / "e.json"))
    with pytest.raises(CheckpointMismatchError, match=r"stage-1 \(MAE pretraining\) checkpoint"
                       rf".*policy.encoder.checkpoint={run.checkpoints / 'encoder.pt'}"):
        evaluate_checkpoint(cfg, env_factory=_never, policy_factory=_never)


def test_bc_resume_of_a_stage1_run_names_the_stages(tmp_path):
    run = _fake_stage1_run(tmp_path / "mae")
    cfg = tiny_bc_config(tmp_path, **QUICK)
    cfg.resume = str(run.root)
    with pytest.raises(CheckpointMismatchError, match=r"stage-1.*resumed by a BC run"):
        train(cfg, env_factory=_never, policy_factory=toy_policy_factory, data_factory=_never)


def test_a_json_file_given_as_checkpoint_is_named_as_such(finished_run, tmp_path):
    cfg = EvalRunConfig(checkpoint=str(finished_run.summary), output=str(tmp_path / "e.json"))
    with pytest.raises(CheckpointMismatchError, match=r"summary.json is not a checkpoint but a "
                                                      r"JSON file"):
        evaluate_checkpoint(cfg, env_factory=_never, policy_factory=_never)


@pytest.mark.parametrize("info", ["{not json", '{"codebase_version": "v3.0", "fps": 10}'])
def test_malformed_lerobot_info_json_names_the_file(tmp_path, info):
    from lift3d_rl.data.lerobot.reader import LeRobotLayout
    from lift3d_rl.data.storage import DatasetError

    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "info.json").write_text(info)
    with pytest.raises(DatasetError, match=r"meta/info.json (is unreadable|lacks \['features'\])"):
        LeRobotLayout(tmp_path)


def test_summarize_skips_and_names_a_truncated_summary(tmp_path):
    from test_summarize import make_run

    from lift3d_rl.reporting import load_runs

    good = make_run(tmp_path / "runs", "pointnet", "button-press", "corner", 0, 1.0, 0.8)
    bad = make_run(tmp_path / "runs", "pointnet", "button-press", "corner", 1, 1.0, 0.8)
    (bad / "summary.json").write_text('{"best_success_rate": 1.0, "la')
    with pytest.warns(RuntimeWarning, match=rf"skipped run {bad}: unreadable"):
        runs = load_runs([tmp_path / "runs"])
    assert [r.path for r in runs] == [good]


def test_wandb_without_network_names_the_ways_out(tmp_path, monkeypatch):
    import torchrl.record.loggers as loggers

    from lift3d_rl.config import LoggerConfig
    from lift3d_rl.training.logger import make_logger

    def no_network(*a, **k):
        raise TimeoutError("Run initialization has timed out after 90.0 sec.")

    monkeypatch.setattr(loggers, "WandbLogger", no_network)
    monkeypatch.setenv("WANDB_API_KEY", "x" * 40)
    monkeypatch.delenv("WANDB_MODE", raising=False)
    with pytest.raises(RuntimeError, match=r"wandb could not start an online run.*timed out.*"
                                           r"logger.backend=csv.*WANDB_MODE=offline"):
        make_logger(LoggerConfig(backend="wandb"), tmp_path)


def test_a_horizon_too_short_for_the_expert_is_named_as_the_cause(tmp_path):
    from test_data_collect import goal_expert

    from lift3d_rl.data import DatasetError

    env_cfg, data_cfg = configs(tmp_path, max_retries=1)
    env_cfg.max_episode_steps = 6  # the suite's horizon is 200 steps
    with pytest.raises(DatasetError, match=r"horizon is the cause: env.max_episode_steps=6 is "
                                           r"shorter than the task's 200 steps"):
        collect(env_cfg, data_cfg, expert=goal_expert(gain=0.0))


def test_evaluation_into_a_full_disk_is_refused_before_playing(finished_run, tmp_path,
                                                                monkeypatch):
    monkeypatch.setattr(disk, "free_bytes", lambda path: 100_000)
    cfg = EvalRunConfig(checkpoint=str(finished_run.best), output=str(tmp_path / "e.json"))
    with pytest.raises(DiskFullError, match="not enough disk space for evaluation results"):
        evaluate_checkpoint(cfg, env_factory=_never, policy_factory=_never)


def test_evaluation_videos_failing_keep_the_results(finished_run, tmp_path, monkeypatch):
    from test_training_toys import make_toy_env

    import lift3d_rl.training.evaluate_checkpoint as ec

    def broken_pipe(*a, **k):
        raise BrokenPipeError(errno.EPIPE, "Broken pipe")

    monkeypatch.setattr(ec, "record_videos", broken_pipe)
    out = tmp_path / "e.json"
    cfg = EvalRunConfig(checkpoint=str(finished_run.best), output=str(out))
    cfg.eval.episodes, cfg.eval.videos = 1, 1
    with pytest.raises(OSError, match=rf"videos failed.*results are saved in {out}"):
        evaluate_checkpoint(cfg, env_factory=make_toy_env, policy_factory=toy_policy_factory)
    assert "eval/success_rate" in out.read_text()


def test_stage1_frame_sizes_are_refused_before_any_rendering(tmp_path):
    from lift3d_rl.config import PretrainConfig
    from lift3d_rl.training.mae import pretrain

    cfg = PretrainConfig(run_dir=str(tmp_path / "run"))
    cfg.frames.image_size, cfg.frames.tasks = 0, ["reach", "no-such-task"]
    with pytest.raises(ValueError, match=r"frames.image_size=0: must be >= 1.*frames.tasks: "
                                         r"unknown MetaWorld task 'no-such-task'"):
        pretrain(cfg)
    assert not (tmp_path / "run").exists()


def test_unknown_task_is_refused_before_the_run_dir_is_claimed(tmp_path):
    cfg = tiny_bc_config(tmp_path, **QUICK, **{"env.task": "button-pres"})
    with pytest.raises(ConfigError, match=r"env.task='button-pres': unknown MetaWorld task"):
        train(cfg, policy_factory=_never, data_factory=_never)  # the suite's own env
    assert not (tmp_path / "run").exists()


def test_evaluation_and_summaries_write_nothing_into_the_current_directory(finished_run,
                                                                           tmp_path):
    import sys

    from test_summarize import make_run

    cwd = tmp_path / "cwd"
    cwd.mkdir()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    repo = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, str(repo / "recipes" / "eval_metaworld.py"),
                           f"checkpoint={tmp_path / 'missing.pt'}"], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode != 0 and "no such file" in done.stderr
    runs = tmp_path / "runs"
    make_run(runs, "pointnet", "button-press", "corner", 0, 1.0, 0.8)
    import importlib.util

    spec = importlib.util.spec_from_file_location("summarize", repo / "recipes" / "summarize.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    here = Path.cwd()
    os.chdir(cwd)
    try:
        assert mod.main([str(runs), "--no-plot"]) == 0
    finally:
        os.chdir(here)
    assert list(cwd.iterdir()) == []  # no outputs/ (hydra) and no results/
    assert (runs / "results" / "results.md").is_file()


@pytest.mark.mujoco
def test_unknown_camera_is_refused_before_the_run_dir_is_claimed(tmp_path):
    cfg = tiny_bc_config(tmp_path, **QUICK, **{"env.camera": "cornerX", "env.image_size": 32,
                                               "env.task": "reach"})
    with pytest.raises(ConfigError, match=r"env.camera='cornerX'.*unknown camera 'cornerX'; "
                                          r"expected one of \[.*'corner2'"):
        train(cfg, policy_factory=_never, data_factory=_never)  # the suite's own env
    assert not (tmp_path / "run").exists()
