"""Convert between LeRobot's ``pretrained_model/`` and our offline-run checkpoints.

* :func:`to_lerobot`: a ``recipes/bc_offline.py`` run (or its ``.pt``) -> a LeRobot
  ``pretrained_model/`` directory (``config.json`` with the recording's calibration, crop
  box and FPS settings; ``model.safetensors``; the pre/post processors, the action stats
  as the unnormaliser's mean/std).
* :func:`to_lerobot` of a simulator BC run (``recipes/bc_metaworld.py``,
  ``lift3d_rl.training.train`` on MetaWorld): a policy of ready clouds (no calibration,
  ``observation.pointcloud`` an input, no cloud step) for ``lerobot-eval
  --env.type=lift3d_metaworld`` (:mod:`.env_config`), its config from the run's resolved env.
* :func:`from_lerobot`: a plugin policy's ``pretrained_model/`` -> an offline-run
  checkpoint that :func:`lift3d_rl.deploy.load_policy` deploys (its recording setup made
  from the config: cameras, crop box, FPS, action stats).

Both keep the weights as they are (the only change is the ``model.`` prefix) and give the
same action on the same frame: ours is ``offset + scale * a`` with the importer's
per-dimension stats, LeRobot's MEAN_STD unnormaliser ``a * std + mean``; the state goes in
as recorded in both (the plugin's default STATE normalisation is IDENTITY, as bc_offline).

Limits: feedforward policies (``lift3d``, ``lift3d_pointnet``); recordings of depth (a
calibration) whose actions were imported as recorded (``--action-rotation none``, no
position scale). DP3 and converted rotations are refused, saying why.

Command line (in the LeRobot venv)::

    python -m lerobot_policy_lift3d.convert to-lerobot runs/offline/<run> out/pretrained_model
    python -m lerobot_policy_lift3d.convert from-lerobot out/pretrained_model ckpt.pt
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from lerobot.configs import NormalizationMode
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_policy_lift3d import _lift3d as L
from lerobot_policy_lift3d.configuration_lift3d import (
    CLOUD_KEY,
    STATE_KEY,
    Lift3DConfig,
    Lift3DPointNetConfig,
    _PointCloudPolicyConfig,
)

__all__ = ["ConversionError", "from_lerobot", "to_lerobot"]


class ConversionError(ValueError):
    """A checkpoint that has no equivalent on the other side (the message says why)."""


def _policy_class(config: _PointCloudPolicyConfig) -> Any:
    from lerobot_policy_lift3d.modeling_lift3d import Lift3DPointNetPolicy, Lift3DPolicy

    return Lift3DPolicy if type(config) is Lift3DConfig else Lift3DPointNetPolicy


def to_lerobot(run: str | Path, out: str | Path) -> Path:
    """Our offline (or simulator) run, directory or ``.pt`` -> LeRobot ``pretrained_model/``
    at ``out``."""
    ckpt = L.checkpoint_file(Path(run))
    payload = L.load_checkpoint(ckpt)
    if not L.is_offline_payload(payload) and "env" in (payload.get("config") or {}):
        return _sim_to_lerobot(ckpt, payload, Path(out))
    if not L.is_offline_payload(payload) or L.DEPLOYMENT not in payload:
        raise ConversionError(
            f"{ckpt} is neither an offline run of this lift3d_rl (recipes/bc_offline.py on "
            "an imported recording, with its recording setup) nor a simulator BC run "
            "(recipes/bc_metaworld.py)")
    cfg = L.offline_config_from_dict(dict(payload["config"]))
    setup = L.RecordingSetup.from_dict(dict(payload[L.DEPLOYMENT]))
    if cfg.policy.name != "feedforward":
        raise ConversionError(f"{ckpt}: policy.name={cfg.policy.name!r}; only feedforward "
                              "policies (lift3d, pointnet*) convert yet")
    if setup.calibration is None:
        raise ConversionError(f"{ckpt} was trained on recorded point clouds (no camera "
                              "calibration): the plugin makes clouds from depth")
    if setup.layout.rotation != "none" or setup.layout.position_scale != 1.0:
        raise ConversionError(
            f"{ckpt}: its actions were converted at import (rotation "
            f"{setup.layout.rotation!r}, position_scale {setup.layout.position_scale}); "
            "LeRobot's action is the recorded one: re-import with --action-rotation none")
    enc = dataclasses.replace(cfg.policy.encoder, pretrained=False, checkpoint=None)
    cls = Lift3DConfig if enc.name == "lift3d" else Lift3DPointNetConfig
    specs = setup.env_specs()
    config = cls(
        device="cpu", encoder=enc, head=dataclasses.replace(cfg.policy.head),
        use_robot_state=cfg.policy.use_robot_state, num_points=setup.num_points,
        crop_low=setup.crop_low, crop_high=setup.crop_high, workspace_low=setup.workspace_low,
        workspace_high=setup.workspace_high, fps_method=setup.fps_method,
        calibration=setup.calibration.to_dict(), push_to_hub=False,
        normalization_mapping={"VISUAL": NormalizationMode.IDENTITY,
                               "STATE": NormalizationMode.IDENTITY,
                               "ACTION": NormalizationMode.MEAN_STD})
    feats = {str(c.key): PolicyFeature(FeatureType.VISUAL, (1, c.height, c.width))
             for c in setup.calibration.cameras}
    if specs.robot_state_shape is not None:
        feats[STATE_KEY] = PolicyFeature(FeatureType.STATE, tuple(specs.robot_state_shape))
    config.input_features = feats
    config.output_features = {"action": PolicyFeature(FeatureType.ACTION, (specs.action_dim,))}
    state = dict(payload["model"])
    offset = state.pop(f"{L.STATS_BUFFER}.offset", None)
    scale = state.pop(f"{L.STATS_BUFFER}.scale", None)
    if offset is None or scale is None:
        offset, scale = torch.zeros(specs.action_dim), torch.ones(specs.action_dim)
    return _save(config, state, offset, scale, Path(out))


def _save(config: _PointCloudPolicyConfig, state: dict[str, Any], offset: torch.Tensor,
          scale: torch.Tensor, out: Path) -> Path:
    from lerobot_policy_lift3d.processor_lift3d import make_lift3d_pre_post_processors

    policy = _policy_class(config)(config)
    policy.model.load_state_dict(state, strict=True)
    policy.save_pretrained(out)
    stats = {"action": {"mean": offset.float(), "std": scale.float()}}
    pre, post = make_lift3d_pre_post_processors(config, dataset_stats=stats)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    return out


def _sim_to_lerobot(ckpt: Path, payload: dict[str, Any], out: Path) -> Path:
    """A simulator BC run (``recipes/bc_metaworld.py``, ``lift3d_rl.training.train``) ->
    a policy of ready clouds for ``lerobot-eval --env.type=lift3d_metaworld``: the
    checkpoint's resolved env (points, crop box = the encoder's workspace box, robot state)
    becomes the config, the clouds come from the env (no calibration, no cloud step)."""
    cfg = L.bc_config_from_dict(dict(payload["config"]))
    env = L.resolve_env_config(cfg.env)
    if env.suite != "metaworld" or len(cfg.env.tasks) > 1:
        raise ConversionError(f"{ckpt}: a {env.suite} run on {cfg.env.task!r}; one MetaWorld "
                              "task converts (--env.type=lift3d_metaworld)")
    if cfg.policy.name != "feedforward" or cfg.policy.conditioning != "none":
        raise ConversionError(f"{ckpt}: policy.name={cfg.policy.name!r}, conditioning="
                              f"{cfg.policy.conditioning!r}; only unconditioned feedforward "
                              "policies (lift3d, pointnet*) convert yet")
    if env.point_rgb or cfg.policy.encoder.use_color:
        raise ConversionError(f"{ckpt}: coloured clouds (env.point_rgb) do not convert")
    enc = dataclasses.replace(cfg.policy.encoder, pretrained=False, checkpoint=None)
    cls = Lift3DConfig if enc.name == "lift3d" else Lift3DPointNetConfig
    config = cls(
        device="cpu", encoder=enc, head=dataclasses.replace(cfg.policy.head),
        use_robot_state=cfg.policy.use_robot_state, num_points=env.num_points,
        crop_low=list(env.crop_low), crop_high=list(env.crop_high), calibration=None,
        push_to_hub=False,
        normalization_mapping={"VISUAL": NormalizationMode.IDENTITY,
                               "STATE": NormalizationMode.IDENTITY,
                               "ACTION": NormalizationMode.MEAN_STD})
    feats = {CLOUD_KEY: PolicyFeature(FeatureType.ENV, (env.num_points, 3))}
    if cfg.policy.use_robot_state:
        feats[STATE_KEY] = PolicyFeature(FeatureType.STATE, (len(env.robot_state_indices),))
    config.input_features = feats
    config.output_features = {"action": PolicyFeature(FeatureType.ACTION, (4,))}
    state = dict(payload["model"])
    offset = state.pop(f"{L.STATS_BUFFER}.offset", None)
    scale = state.pop(f"{L.STATS_BUFFER}.scale", None)
    if offset is None or scale is None:  # MetaWorld's actions are the policy's as they are
        offset, scale = torch.zeros(4), torch.ones(4)
    return _save(config, state, offset, scale, out)


def from_lerobot(pretrained: str | Path, out: str | Path, *, task: str | None = None) -> Path:
    """A plugin policy's ``pretrained_model/`` -> our offline checkpoint ``out`` (``.pt``)."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.processor import UnnormalizerProcessorStep

    pretrained = Path(pretrained)
    config = PreTrainedConfig.from_pretrained(pretrained)
    if config.type not in ("lift3d", "lift3d_pointnet"):
        raise ConversionError(f"{pretrained} is a {config.type!r} policy; lift3d and "
                              "lift3d_pointnet convert")
    norm = {str(k): NormalizationMode(v) for k, v in config.normalization_mapping.items()}
    if config.use_robot_state and norm.get("STATE") != NormalizationMode.IDENTITY:
        raise ConversionError(f"{pretrained} normalises the state ({norm.get('STATE')}); our "
                              "policies take it as recorded: train with STATE IDENTITY (the "
                              "plugin's default)")
    if norm.get("ACTION") not in (NormalizationMode.MEAN_STD, NormalizationMode.IDENTITY):
        raise ConversionError(f"{pretrained}: ACTION {norm.get('ACTION')}; MEAN_STD or "
                              "IDENTITY convert")
    if config.calibration is None:
        raise ConversionError(
            f"{pretrained} is a policy of ready clouds (no camera calibration: a simulator "
            "run converted for lerobot-eval --env.type=lift3d_metaworld); our original run "
            "is that policy's checkpoint (recipes/eval_metaworld.py evaluates it)")
    policy = _policy_class(config).from_pretrained(pretrained, config=config)
    _, post = make_pre_post_processors(config, pretrained_path=str(pretrained))
    a_dim = int(config.output_features["action"].shape[0])
    mean, std = torch.zeros(a_dim), torch.ones(a_dim)
    low, high = torch.full((a_dim,), -1.0), torch.ones(a_dim)
    for step in post.steps:
        if isinstance(step, UnnormalizerProcessorStep) and "action" in (step.stats or {}):
            s = step.stats["action"]
            if norm.get("ACTION") == NormalizationMode.MEAN_STD:
                mean = torch.as_tensor(s["mean"]).float().reshape(a_dim)
                std = torch.as_tensor(s["std"]).float().reshape(a_dim)
            low = torch.as_tensor(s.get("min", low)).float().reshape(a_dim)
            high = torch.as_tensor(s.get("max", high)).float().reshape(a_dim)
    stats = L.ActionStats(mean=tuple(mean.tolist()), std=tuple(std.tolist()),
                          low=tuple(low.tolist()), high=tuple(high.tolist()))
    state_ft = (config.input_features or {}).get(STATE_KEY)
    specs = L.EnvSpecs(action_shape=(a_dim,), action_low=float(low.min()),
                       action_high=float(high.max()),
                       robot_state_shape=tuple(state_ft.shape) if state_ft is not None else None)
    from lerobot_policy_lift3d.modeling_lift3d import env_config

    cal = L.CameraRig.from_dict(config.calibration, source=str(pretrained / "config.json"))
    box = config.workspace_box or ([-1.0] * 3, [1.0] * 3)
    name = task or pretrained.name
    setup = L.RecordingSetup(
        task=name, frame=cal.frame, calibration=cal, num_points=config.num_points,
        crop_low=config.crop_low, crop_high=config.crop_high, workspace_low=list(box[0]),
        workspace_high=list(box[1]), fps_method=config.fps_method, layout=L.ActionLayout(),
        stats=stats, action_names=[f"a{i}" for i in range(a_dim)], specs=specs.to_dict(),
        state_key=STATE_KEY if state_ft is not None else None,
        source={"format": "lerobot_policy", "path": str(pretrained.resolve())},
        dataset=str(pretrained))
    module = policy.model
    L.attach_action_stats(module, stats)
    getattr(module, L.STATS_BUFFER).offset.copy_(mean)  # exactly LeRobot's mean and std
    getattr(module, L.STATS_BUFFER).scale.copy_(std)
    env = dataclasses.replace(env_config(config), task=name)
    run_cfg = L.OfflineBCConfig(dataset=str(pretrained), policy=config.lift3d_policy_config(),
                                env=env)
    out = Path(out)
    L.save_checkpoint(out, model=module, optimizer=torch.optim.SGD(module.parameters(), lr=0.0),
                      scheduler=None, config=dataclasses.asdict(run_cfg),
                      counters={"epoch": 0, "step": 0},
                      extras={L.DEPLOYMENT: setup.to_dict()})
    return out


def main(argv: Sequence[str] | None = None) -> Path:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("to-lerobot", help="our offline run -> LeRobot pretrained_model/")
    a.add_argument("run")
    a.add_argument("out")
    b = sub.add_parser("from-lerobot", help="LeRobot pretrained_model/ -> our .pt")
    b.add_argument("pretrained")
    b.add_argument("out")
    b.add_argument("--task", default=None)
    args = p.parse_args(argv)
    import lerobot_policy_lift3d  # noqa: F401  (registers the types)

    if args.cmd == "to-lerobot":
        return to_lerobot(args.run, args.out)
    return from_lerobot(args.pretrained, args.out, task=args.task)


if __name__ == "__main__":
    print(main())
