"""Behaviour cloning on an imported recording without a simulator (recipes/bc_offline.py)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from real_scene import one_camera, render
from scipy.spatial.transform import Rotation

from lift3d_rl import keys
from lift3d_rl.config import (
    EncoderConfig,
    EvalConfig,
    HeadConfig,
    LoggerConfig,
    OfflineBCConfig,
    OptimConfig,
    PolicyConfig,
)
from lift3d_rl.data.lerobot.recordings import import_lerobot
from lift3d_rl.data.lerobot.writer import write_lerobot
from lift3d_rl.data.recordings import ImportSettings, RecordedEpisode, load_real_dataset
from lift3d_rl.data.recordings.actions import ActionLayout, action_stats_from_state_dict
from lift3d_rl.runs.checkpoint import load_checkpoint
from lift3d_rl.training.offline import REPLAY_PLOT, train_offline

pytest.importorskip("pyarrow")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """4 episodes of 8 steps: the box slides along x and the (quaternion) action follows it."""
    tmp = tmp_path_factory.mktemp("offline")
    cal = one_camera()
    eps = []
    for e in range(4):
        x = 0.02 * np.arange(8) + 0.01 * e
        quat = Rotation.from_euler("z", 300 * x[:, None], degrees=True).as_quat()
        act = np.concatenate([np.stack([x, 0 * x, 0.2 + 0 * x], 1), quat,
                              (x > 0.08)[:, None].astype(float)], 1)
        eps.append(RecordedEpisode(index=e, source="mem", action=act, task="push",
                                   state=np.stack([x, x ** 2], 1).astype(np.float32),
                                   depth={"front": np.stack([render(cal.cameras[0], (v, 0.0))
                                                             for v in x])}))
    src = write_lerobot(tmp / "src", eps, cal, version="v3.0", depth_format="png")
    return import_lerobot(src, tmp / "ds", ImportSettings(
        num_points=64, crop_low=[-0.5, -0.5, 0.01], crop_high=[0.5, 0.5, 0.5],
        actions=ActionLayout(rotation="quat_xyzw"), val_episode_ids=[3]))


def _cfg(dataset, run_dir, **kw) -> OfflineBCConfig:
    return OfflineBCConfig(
        dataset=str(dataset), run_dir=str(run_dir),
        policy=PolicyConfig(encoder=EncoderConfig(name="pointnet_lite"),
                            head=HeadConfig(name="mlp", hidden=[32])),
        optim=OptimConfig(batch_size=8, epochs=3, lr=1e-3), eval=EvalConfig(every_epochs=1),
        logger=LoggerConfig(backend="csv", exp_name="offline"), **kw)


def test_offline_run_reports_physical_errors_and_carries_stats(dataset, tmp_path):
    summary = train_offline(_cfg(dataset, tmp_path / "run"))
    run = tmp_path / "run"
    for name in ("config.yaml", "metrics.csv", REPLAY_PLOT, "summary.json",
                 "checkpoints/best.pt", "checkpoints/last.pt"):
        assert (run / name).is_file(), name
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert len(rows) == 3
    for col in ("val/loss", "val/pos_mm", "val/x_mm", "val/rot_deg", "val/gripper"):
        assert np.isfinite(float(rows[-1][col])), col
    assert summary["val_errors"]["val/pos_mm"] == pytest.approx(float(rows[-1]["val/pos_mm"]))
    assert summary["best_val_loss"] == min(float(r["val/loss"]) for r in rows)
    # the checkpoint carries the dataset's stats: normalised outputs map to metres
    ds = load_real_dataset(dataset)
    off, sc = action_stats_from_state_dict(load_checkpoint(run / "checkpoints/best.pt")["model"])
    ref_off, ref_sc = ds.stats.offset_scale()
    assert torch.allclose(off, ref_off) and torch.allclose(sc, ref_sc)
    assert json.loads((run / "summary.json").read_text())["action_names"][-1] == "gripper"
    again = train_offline(_cfg(dataset, run, resume="auto"))  # finished: nothing trained
    assert again == json.loads((run / "summary.json").read_text())


def test_physical_errors_are_the_denormalised_errors(dataset, tmp_path):
    cfg = _cfg(dataset, tmp_path / "run", rotation_loss=True)
    summary = train_offline(cfg)
    ds = load_real_dataset(dataset)
    payload = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    from lift3d_rl.models import make_policy_for_env

    policy = make_policy_for_env(cfg.policy, ds.env_config(), ds.specs())
    from lift3d_rl.data.recordings.actions import attach_action_stats

    attach_action_stats(policy, ds.stats)
    policy.load_state_dict(payload["model"])
    policy.eval()
    with torch.no_grad():
        pred = policy.action_normalizer(policy(ds.val.exclude(keys.ACTION)).get(keys.ACTION))
    # computed here from the definitions (numpy, scipy), not with action_errors
    p, t = pred.double().numpy(), ds.val.get(keys.ACTION).double().numpy()
    pos_mm = np.linalg.norm(p[:, :3] - t[:, :3], axis=1).mean() * 1000
    x_mm = np.abs(p[:, 0] - t[:, 0]).mean() * 1000
    rel = Rotation.from_matrix(_gram_schmidt(p[:, 3:9])).inv() * Rotation.from_matrix(
        _gram_schmidt(t[:, 3:9]))
    rot_deg = np.rad2deg(rel.magnitude()).mean()
    gripper = np.abs(p[:, 9] - t[:, 9]).mean()
    val = summary["val_errors"]
    assert val["val/pos_mm"] == pytest.approx(pos_mm, rel=1e-4)
    assert val["val/x_mm"] == pytest.approx(x_mm, rel=1e-4)
    assert val["val/rot_deg"] == pytest.approx(rot_deg, rel=1e-4, abs=1e-3)
    assert val["val/gripper"] == pytest.approx(gripper, rel=1e-4)
    assert pos_mm > 0.1 and rot_deg > 0.01  # an untrained-enough model: the errors are real


def _gram_schmidt(r6: np.ndarray) -> np.ndarray:
    """``(T, 6)`` (first column, second column) -> ``(T, 3, 3)`` rotation matrices."""
    a = r6[:, :3] / np.linalg.norm(r6[:, :3], axis=1, keepdims=True)
    b = r6[:, 3:] - (a * r6[:, 3:]).sum(1, keepdims=True) * a
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    return np.stack([a, b, np.cross(a, b)], axis=-1)


def test_offline_errors_name_the_fix(dataset, tmp_path):
    with pytest.raises(ValueError, match="set dataset="):
        train_offline(OfflineBCConfig())
    from lift3d_rl.data.storage import DatasetNotFoundError

    with pytest.raises(DatasetNotFoundError, match="import it first"):
        train_offline(_cfg(tmp_path / "nope", tmp_path / "run"))


def test_recipe_command_line_and_resume(dataset, tmp_path):
    run = tmp_path / "run"
    args = [sys.executable, str(ROOT / "recipes" / "bc_offline.py"), f"dataset={dataset}",
            "+method=pointnet_lite", "optim.epochs=1", "optim.batch_size=8",
            "eval.every_epochs=1", f"run_dir={run}", "hydra.run.dir=" + str(tmp_path / "h")]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    done = subprocess.run(args, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert '"val/rot_deg"' in done.stdout and (run / REPLAY_PLOT).is_file()
    again = subprocess.run(args + ["resume=auto"], capture_output=True, text=True, env=env,
                           timeout=600)
    assert again.returncode == 0 and "nothing to do" in again.stdout + again.stderr


def test_visualize_shows_imported_episodes_and_offline_runs(dataset, tmp_path):
    from lift3d_rl.data.view import export_episode, resolve_dataset

    written = export_episode(dataset, tmp_path / "viz", episode=3, split="val", video=False)
    assert written[0].name == "episode3.png" and written[0].stat().st_size > 0
    assert len([p for p in written if p.suffix == ".ply"]) == 4
    run = tmp_path / "run"
    train_offline(_cfg(dataset, run, replay_episodes=1))
    assert resolve_dataset(run, "val") == (Path(dataset), "val")


def test_diffusion_preset_trains_offline(dataset, tmp_path):
    from lift3d_rl.config import DiffusionConfig

    cfg = _cfg(dataset, tmp_path / "run")
    cfg.policy = PolicyConfig(name="diffusion", encoder=EncoderConfig(name="dp3_encoder"),
                              diffusion=DiffusionConfig(horizon=4, obs_steps=2, action_steps=2,
                                                        down_dims=[16, 32], inference_steps=2,
                                                        state_mlp=[16], ema=False))
    cfg.optim = OptimConfig(batch_size=8, epochs=2)
    summary = train_offline(cfg)
    rows = list(csv.DictReader((tmp_path / "run" / "metrics.csv").open()))
    train_loss = [float(r["train/loss"]) for r in rows]
    val_loss = [float(r["val/loss"]) for r in rows]
    assert len(rows) == 2
    # it learns: the denoising loss falls on both splits (seeded: 0.39 -> 0.29 train,
    # 0.32 -> 0.29 validation when measured)
    assert train_loss[1] < 0.9 * train_loss[0]
    assert val_loss[1] < val_loss[0]
    assert summary["best_val_loss"] == pytest.approx(min(val_loss))
    assert all(np.isfinite(v) for v in summary["val_errors"].values())
    assert (tmp_path / "run" / REPLAY_PLOT).is_file()
