"""``load_policy(run)``: a checkpoint and its run's settings as a :class:`DeployedPolicy`.

The policy is rebuilt the way checkpoint evaluation rebuilds it (the config upgraded to
today's layout, the digest verified, no weight downloaded); the run's simulator gives the
camera the policy was trained with and the meaning of its actions. A run trained on an
imported recording (``recipes/bc_offline.py``) builds no simulator: its checkpoint holds
the recording's setup (:mod:`lift3d_rl.deploy.offline`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from lift3d_rl.cameras import CameraCalibration, PinholeCamera
from lift3d_rl.data.recordings.actions import action_stats_from_state_dict, attach_action_stats
from lift3d_rl.deploy.actions import ActionGroup, ActionMeaning, action_meaning
from lift3d_rl.deploy.offline import is_offline_payload, load_offline_policy
from lift3d_rl.deploy.policy import DeployedPolicy
from lift3d_rl.envs import camera_from_mujoco, make_env
from lift3d_rl.envs.cameras import camera_id
from lift3d_rl.envs.stack import task_gym
from lift3d_rl.envs.suite import resolve_env_config
from lift3d_rl.runs.checkpoint import load_checkpoint, stage1_problem
from lift3d_rl.runs.config import bc_config_from_dict, without_weight_sources
from lift3d_rl.runs.device import resolve_device
from lift3d_rl.runs.policy import make_policy_default, policy_env, restore_policy
from lift3d_rl.runs.rundir import checkpoint_file
from lift3d_rl.weights import CheckpointMismatchError

__all__ = ["CALIBRATION_FILE", "load_policy"]

CALIBRATION_FILE = "calibration.json"  # a run directory's camera (imported datasets)

def _checkpoint_path(path: str | Path) -> Path:
    path = Path(path)
    ckpt = checkpoint_file(path)
    if ckpt.is_dir():
        held = sorted(str(p.relative_to(path)) for p in path.rglob("*.pt"))
        raise FileNotFoundError(
            f"{path} is a directory without checkpoints/best.pt"
            + (f"; it holds {held}: pass one of them" if held else
               " (and no .pt file): pass a run directory or a checkpoint file"))
    if not ckpt.exists():
        raise FileNotFoundError(f"no checkpoint at {path} (pass a run directory or a .pt file)")
    return ckpt


def _check_is_policy(payload: Mapping[str, Any], given: str | Path, ckpt: Path) -> None:
    """Refuse a lift3d_rl file that is no stage-2 policy (a stage-1 MAE checkpoint or its
    ``encoder.pt``), saying what it is and what to pass instead."""
    if problem := stage1_problem(payload, given if ckpt.name != "encoder.pt" else ckpt,
                                 "deployed"):
        raise CheckpointMismatchError(
            f"{problem}, then deploy that BC run (its directory, or "
            "<run>/checkpoints/best.pt)")
    missing = [k for k in ("model", "config") if not isinstance(payload.get(k), dict)]
    if missing:
        raise CheckpointMismatchError(
            f"{ckpt} is a lift3d_rl file but no policy checkpoint: it lacks {missing} (it "
            f"holds {sorted(payload)}). Pass the directory of a BC run (recipes/bc_metaworld.py "
            "or recipes/bc_offline.py) or its checkpoints/best.pt")


def _sim_camera(env_cfg: Any, env_factory: Any) -> tuple[Any, bool, Any]:
    """The run's camera at an episode start, whether it moves, and the raw sim env."""
    env = (env_factory or make_env)(env_cfg)
    try:
        env.reset()
        raw = task_gym(env).unwrapped
        cid = camera_id(raw.model, env_cfg.camera)
        moves = int(raw.model.cam_bodyid[cid]) != 0  # not on the world body
        cam = camera_from_mujoco(raw.model, raw.data, env_cfg.camera, env_cfg.image_size,
                                 env_cfg.image_size)
        meaning_src = raw
    finally:
        env.close()
    return cam, moves, meaning_src


_ROBOT_STATE_DOCS = {
    "metaworld": "end-effector (TCP) xyz in metres, world frame, + gripper opening in [0, 1]",
    "adroit": "arm + hand joint positions (rad; the arm's slides in m), the env's order",
}


def load_policy(path: str | Path, *, device: str | torch.device = "cpu",
                calibration: Any = None, accept_calibration: bool = False,
                seed: int | None = None, torch_threads: int | None = None,
                env_factory: Any = None) -> DeployedPolicy:
    """Load a run directory (its ``checkpoints/best.pt``) or a checkpoint for acting.

    The checkpoint's digest is verified and its config upgraded to today's layout, as every
    loader does; no weight is downloaded (the checkpoint holds them all).

    Args:
        path: a run directory or a ``.pt`` checkpoint.
        device: where the model runs (``"cpu"``, ``"cuda"``, ...).
        calibration: the camera, replacing the run's (a
            :class:`~lift3d_rl.cameras.CameraCalibration`, its dict or
            a JSON/YAML file). Default: ``<run>/calibration.json`` if there is one, else the
            simulator camera the run was trained with. Offline runs: the calibration
            recorded in the checkpoint (all cameras); a replacement is a calibration in
            the dataset's layout (:mod:`lift3d_rl.cameras.rig`), or for one camera
            any of the above.
        accept_calibration: accept calibrations that differ from the run's camera.
        seed: seeds the sampling noise of diffusion policies (DP3); None: torch's global RNG.
        torch_threads: intra-op threads for ``act`` (None: torch's setting).
        env_factory: ``make_env``-like callable (tests); default ``lift3d_rl.envs.make_env``
            (offline runs build no env).

    Raises:
        FileNotFoundError: nothing loadable at ``path`` (the message lists what is there).
        CheckpointCorruptedError: the file is damaged (digest, truncation, NaN weights).
        CheckpointMismatchError: not a lift3d_rl checkpoint (e.g. ``torch.save(model)``),
            a newer format, or no policy (a stage-1 MAE checkpoint or its ``encoder.pt``).
        CalibrationMismatchError: ``calibration`` differs from the run's camera.
    """
    ckpt = _checkpoint_path(path)
    payload = load_checkpoint(ckpt)
    _check_is_policy(payload, path, ckpt)
    if is_offline_payload(payload):  # trained on an imported recording: no simulator
        return load_offline_policy(ckpt, payload, device=device, calibration=calibration,
                                   accept_calibration=accept_calibration, seed=seed,
                                   torch_threads=torch_threads)
    policy = _load_sim_policy(ckpt, payload, device=device, seed=seed,
                              torch_threads=torch_threads,
                              accept_calibration=accept_calibration, env_factory=env_factory)
    if calibration is not None:
        policy.use_calibration(calibration, accept_calibration)
    return policy


def _load_sim_policy(ckpt: Path, payload: Mapping[str, Any], *, device: str | torch.device,
                     seed: int | None, torch_threads: int | None, accept_calibration: bool,
                     env_factory: Any) -> DeployedPolicy:
    """The policy of a run on a simulator: its env gives the specs, camera and actions."""
    bc_cfg = without_weight_sources(bc_config_from_dict(payload["config"]))
    dev = resolve_device(str(device))
    module = make_policy_default(bc_cfg, env_factory)
    stats = action_stats_from_state_dict(payload["model"])
    if stats is not None:  # trained on normalised actions: keep the stats with the model
        attach_action_stats(module, stats)
    module = restore_policy(module, payload["model"], dev, seed)
    env_cfg, specs = policy_env(bc_cfg.env, env_factory)
    env_cfg = resolve_env_config(env_cfg)
    cam, moves, raw = _sim_camera(env_cfg, env_factory)
    run_file = ckpt.parent.parent / CALIBRATION_FILE
    run_camera: CameraCalibration | PinholeCamera = (
        CameraCalibration.load(run_file) if run_file.is_file() else cam)
    meaning = action_meaning(env_cfg.suite, raw, specs.action_dim, specs.action_low,
                             specs.action_high)
    if stats is not None:
        meaning = _normalised_meaning(specs.action_dim, *stats)
    return DeployedPolicy(
        module, config=bc_cfg, env_cfg=env_cfg, specs=specs, checkpoint=ckpt, camera=run_camera,
        camera_moves=moves, actions=meaning,
        robot_state_doc=_ROBOT_STATE_DOCS.get(env_cfg.suite, "the run's robot state"),
        device=dev, torch_threads=torch_threads, accept_calibration=accept_calibration)


def _normalised_meaning(dim: int, offset: torch.Tensor, scale: torch.Tensor) -> ActionMeaning:
    """The actions of a policy trained on normalised actions: ``offset + scale * action``."""
    return ActionMeaning(
        dim, -math.inf, math.inf,
        "the policy outputs actions normalised with the training data's per-dimension "
        "statistics; physical = offset + scale * action, in the dataset's units",
        (ActionGroup("action", 0, dim, "dataset units", "the recorded action's dimensions"),),
        tuple(float(x) for x in scale.reshape(-1)),
        tuple(float(x) for x in offset.reshape(-1)))
