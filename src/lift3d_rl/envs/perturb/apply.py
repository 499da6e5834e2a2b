"""Turn a :class:`~lift3d_rl.config.PerturbConfig` into a perturbed env."""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

from lift3d_rl.cameras import PinholeCamera
from lift3d_rl.config import EnvConfig, PerturbConfig
from lift3d_rl.envs.cameras import camera_id
from lift3d_rl.envs.perturb.camera import world_pose
from lift3d_rl.envs.perturb.distractors import add_distractor_slots
from lift3d_rl.envs.perturb.layout import widen_reset_space
from lift3d_rl.envs.perturb.noise import DepthNoise, noise_active, resolve_noise
from lift3d_rl.envs.perturb.scene import (
    APPEARANCE_MODES,
    SceneFacts,
    ScenePerturbation,
    camera_active,
    lighting_active,
)
from lift3d_rl.envs.stack import gym_env_of
from lift3d_rl.envs.suite import resolve_env_config
from lift3d_rl.envs.transforms import DepthToPointCloud, MujocoDepthRender

__all__ = ["active_factors", "describe", "perturb_env", "perturb_problems", "perturbed_factory"]


def active_factors(cfg: PerturbConfig) -> list[str]:
    """Names of the factors ``cfg`` switches on (``[]``: the original scene)."""
    out = []
    if camera_active(cfg):
        out.append("camera_nominal" if cfg.camera.pose == "nominal" else "camera")
    if noise_active(cfg.noise):
        out.append("noise")
    if lighting_active(cfg):
        out.append("lighting")
    if cfg.distractors.count:
        out.append("distractors")
    if cfg.layout.factor != 1:
        out.append("layout")
    return out


# offsets beyond these are no viewpoint change a camera can make (a full turn, or a tilt
# past the vertical; the orbit clamps the elevation to 1..89 degrees above the target)
CAMERA_LIMITS = {"azimuth": (-180.0, 180.0), "elevation": (-90.0, 90.0)}


def unknown_fields(cfg: Any, prefix: str) -> list[str]:
    """Keys set on ``cfg`` (a dataclass tree) that are none of its fields, e.g. hydra's
    ``+eval.perturb.blur=3``: accepted by the config, then ignored (an unperturbed run)."""
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        return []
    names = [f.name for f in dataclasses.fields(cfg)]
    out = [f"{prefix}.{k}: unknown option; {prefix} has {names}"
           for k in vars(cfg) if k not in names and not k.startswith("_")]
    for name in names:
        out += unknown_fields(getattr(cfg, name), f"{prefix}.{name}")
    return out


def perturb_problems(cfg: PerturbConfig, prefix: str = "eval.perturb") -> list[str]:
    """Every bad option of ``cfg``, each naming its field (checked before any rollout)."""
    out = unknown_fields(cfg, prefix)
    if out:  # the factors are {camera, noise, lighting, distractors, layout} (+ seed)
        return out

    def rng(values: Any, name: str, low: float = float("-inf"),
            high: float = float("inf")) -> None:
        v = list(values)
        if len(v) != 2 or not all(isinstance(x, int | float) and math.isfinite(x) for x in v) \
                or v[0] > v[1] or v[0] < low or v[1] > high:
            bound = (f" within [{low:g}, {high:g}]" if high < float("inf")
                     else f", low >= {low}" if low > float("-inf") else "")
            out.append(f"{prefix}.{name}={v}: must be a [low, high] range of finite "
                       f"numbers{bound}")

    for name in ("azimuth", "elevation", "distance"):
        rng(getattr(cfg.camera, name), f"camera.{name}", *CAMERA_LIMITS.get(name, ()))
    if cfg.camera.pose not in ("true", "nominal"):
        out.append(f"{prefix}.camera.pose={cfg.camera.pose!r}: must be 'true' or 'nominal'")
    try:
        resolve_noise(cfg.noise)
    except ValueError as err:
        out.append(str(err))
    rng(cfg.lighting.intensity, "lighting.intensity", 0.0)
    for name in ("color", "direction"):
        if getattr(cfg.lighting, name) < 0:
            out.append(f"{prefix}.lighting.{name}={getattr(cfg.lighting, name)}: must be >= 0")
    for name in ("table", "background"):
        if getattr(cfg.lighting, name) not in APPEARANCE_MODES:
            out.append(f"{prefix}.lighting.{name}={getattr(cfg.lighting, name)!r}: expected one "
                       f"of {list(APPEARANCE_MODES)}")
    if cfg.distractors.count < 0:
        out.append(f"{prefix}.distractors.count={cfg.distractors.count}: must be >= 0")
    rng(cfg.distractors.size, "distractors.size", 1e-3)
    if cfg.distractors.clearance < 0:
        out.append(f"{prefix}.distractors.clearance={cfg.distractors.clearance}: must be >= 0")
    if cfg.layout.factor < 1:
        out.append(f"{prefix}.layout.factor={cfg.layout.factor}: must be >= 1")
    return out


def describe(cfg: PerturbConfig) -> dict[str, Any]:
    """What evaluation results record: the factor label and the whole config."""
    factors = active_factors(cfg)
    return {"factor": "+".join(factors) or "original", "factors": factors,
            "config": dataclasses.asdict(cfg)}


def perturb_env(env: Any, cfg: PerturbConfig, env_cfg: EnvConfig) -> Any:
    """Add ``cfg``'s perturbations to an unbatched env built by
    :func:`~lift3d_rl.envs.make_env` (before its first reset); returns it.

    Inserts :class:`~lift3d_rl.envs.perturb.scene.ScenePerturbation` before the depth
    render and :class:`~lift3d_rl.envs.perturb.noise.DepthNoise` after it, rebuilds the
    model with distractor slots, widens the reset box; with ``camera.pose="nominal"`` the
    back-projection keeps the unmoved camera.

    Raises:
        ValueError: bad options (each names the field), or a factor the suite lacks.
    """
    if cfg.camera.pose not in ("true", "nominal"):
        raise ValueError(f"eval.perturb.camera.pose must be 'true' or 'nominal'; got "
                         f"{cfg.camera.pose!r}")
    if cfg.distractors.count < 0:
        raise ValueError(f"eval.perturb.distractors.count must be >= 0; got "
                         f"{cfg.distractors.count}")
    if not active_factors(cfg):
        return env
    env_cfg = resolve_env_config(env_cfg)
    raw = getattr(gym_env_of(env), "unwrapped", None)
    if raw is None or not hasattr(raw, "model"):
        raise TypeError("perturbed evaluation needs an unbatched MuJoCo env from make_env")
    facts = SceneFacts.of_suite(env_cfg.suite)
    if cfg.layout.factor != 1:
        widen_reset_space(raw, cfg.layout.factor, facts.table_low, facts.table_high)
    bodies = add_distractor_slots(raw, cfg.distractors.count) if cfg.distractors.count else []
    renders = [i for i, t in enumerate(env.transform) if isinstance(t, MujocoDepthRender)]
    if noise_active(cfg.noise):  # after each camera's render, last first (indices hold)
        for k, i in reversed(list(enumerate(renders))):
            render = env.transform[i]
            stream = "noise" if k == 0 else f"noise/{render.camera}"
            env.insert_transform(i + 1, DepthNoise(cfg.noise, cfg.seed,
                                                   depth_key=render.depth_key, stream=stream))
    centre = [(lo + hi) / 2 for lo, hi in zip(env_cfg.crop_low, env_cfg.crop_high, strict=True)]
    if camera_active(cfg) or lighting_active(cfg) or bodies:
        env.insert_transform(renders[0], ScenePerturbation(cfg, env_cfg.camera, centre, facts,
                                                           bodies))
    if camera_active(cfg) and cfg.camera.pose == "nominal":
        for t in env.transform:
            if isinstance(t, DepthToPointCloud) and isinstance(t.camera, str):
                t.camera = _fixed_camera(raw.model, t.camera, env_cfg.image_size)
    return env


def _fixed_camera(model: Any, name: str, size: int) -> PinholeCamera:
    """Camera ``name`` at its current (unmoved) pose, fixed: what an uncalibrated cloud uses."""
    cam = camera_id(model, name)
    pos, rot = world_pose(model, cam)
    return PinholeCamera.from_arrays(model.cam_fovy[cam], size, size, [float(v) for v in pos],
                                     rot, float(model.vis.map.zfar * model.stat.extent))


def _make(factory: Any, cfg: PerturbConfig, env_cfg: EnvConfig, **kwargs: Any) -> Any:
    env = factory(env_cfg, **kwargs)
    try:
        return perturb_env(env, cfg, env_cfg)
    except BaseException:
        env.close()
        raise


def perturbed_factory(factory: Any, cfg: PerturbConfig) -> Any:
    """A ``make_env``-like factory whose envs carry ``cfg``'s perturbations (picklable)."""
    if not active_factors(cfg):
        return factory
    return functools.partial(_make, factory, cfg)
