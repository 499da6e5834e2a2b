"""Per-episode scene changes inside the env: camera pose, lights, colours, distractors.

:class:`ScenePerturbation` sits in the env's transform chain before the depth render. At
every reset it restores the nominal scene, draws this episode's perturbation from
``(seed, layout seed)`` and writes it into the MuJoCo model (``cam_pos``/``cam_quat``,
``light_*``, ``geom_matid``/``geom_rgba``, the distractor bodies), then updates the
derived positions (:func:`~lift3d_rl.envs.cameras.update_positions`). Nothing here touches ``qpos``,
``qvel`` or any task body, so the task's observation, reward and success are unchanged.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform

from lift3d_rl.config import PerturbConfig
from lift3d_rl.envs.benchmark import load_benchmark
from lift3d_rl.envs.cameras import camera_id, update_positions
from lift3d_rl.envs.perturb.camera import axis_rotation, orbit, set_world_pose, world_pose
from lift3d_rl.envs.perturb.distractors import place_distractors, support_surfaces
from lift3d_rl.envs.perturb.seeding import episode_rng
from lift3d_rl.envs.stack import gym_env_of
from lift3d_rl.envs.transforms._base import find_mujoco_sim
from lift3d_rl.envs.transforms.fuse import camera_names

__all__ = ["APPEARANCE_MODES", "SceneFacts", "ScenePerturbation", "camera_active",
           "lighting_active"]

APPEARANCE_MODES = ("none", "color", "texture")


@dataclasses.dataclass(frozen=True)
class SceneFacts:
    """What a suite's benchmark definition says about its scene (``perturb`` section)."""

    table_bodies: tuple[str, ...]
    background_bodies: tuple[str, ...]
    table_low: tuple[float, float]
    table_high: tuple[float, float]
    table_z: float
    max_raise: float = 0.0  # m: static plates up to this far above the top count as table

    @classmethod
    def of_suite(cls, suite: str) -> SceneFacts:
        """Read ``conf/envs/<suite>.yaml``'s ``perturb`` section.

        Raises:
            ValueError: the definition has no ``perturb`` section.
        """
        facts = load_benchmark(suite).get("perturb")
        if not facts:
            raise ValueError(f"{suite}.yaml has no `perturb` section (table bodies, table top): "
                             "perturbed evaluation needs it")
        top = facts["table_top"]
        return cls(tuple(facts["table_bodies"]), tuple(facts["background_bodies"]),
                   tuple(top["low"]), tuple(top["high"]), float(top["z"]),
                   float(top.get("max_raise", 0.0)))


def _range(values: Sequence[float], name: str) -> tuple[float, float]:
    if len(values) != 2 or values[0] > values[1]:
        raise ValueError(f"eval.perturb.{name} is a [low, high] range; got {list(values)}")
    return float(values[0]), float(values[1])


def camera_active(cfg: PerturbConfig) -> bool:
    c = cfg.camera
    return any(v != 0 for v in (*c.azimuth, *c.elevation, *c.distance))


def lighting_active(cfg: PerturbConfig) -> bool:
    li = cfg.lighting
    return (tuple(li.intensity) != (1.0, 1.0) or li.color != 0 or li.direction != 0
            or li.table != "none" or li.background != "none")


def _body_geoms(model: Any, names: Sequence[str], part: str) -> list[int]:
    """Geoms of the named bodies this scene has (a task's scene may lack some, e.g.
    MetaWorld's hand-insert has no retaining wall); none of them at all is an error."""
    ids = {b for b in (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in names)
           if b >= 0}
    if not ids:
        raise ValueError(f"the scene has none of the {part} bodies {list(names)} "
                         f"(benchmark `perturb` section, {part}_bodies)")
    return [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in ids]


class ScenePerturbation(Transform):
    """Camera shift, lighting / appearance and distractor placement, drawn per episode.

    Args:
        cfg: the perturbation config (its ``noise`` and ``layout`` parts act elsewhere).
        camera: the env's camera name, or its cameras' names (a fused rig): each is shifted
            by its own draw from the ranges (cameras are mounted one by one).
        centre: ``(3,)`` workspace-box centre (the camera's orbit target is the point of
            its optical axis nearest it).
        facts: the suite's scene facts.
        distractor_bodies: ids of the distractor slots added to the model
            (:func:`~lift3d_rl.envs.perturb.distractors.add_distractor_slots`).

    Attributes:
        last: what the latest reset drew (``camera``: the first camera's
            :class:`~lift3d_rl.envs.perturb.camera.CameraOrbit`, ``cameras``: every
            camera's, by name; ``lights``; ``distractors``: records), for tests and logs.
    """

    def __init__(self, cfg: PerturbConfig, camera: str | Sequence[str], centre: Sequence[float],
                 facts: SceneFacts, distractor_bodies: Sequence[int] = ()) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.cfg, self.facts = cfg, facts
        self.cameras = camera_names(camera)
        self.centre = np.asarray(centre, dtype=np.float64)
        self.distractor_bodies = list(distractor_bodies)
        for name in ("azimuth", "elevation", "distance"):
            _range(getattr(cfg.camera, name), f"camera.{name}")
        _range(cfg.lighting.intensity, "lighting.intensity")
        _range(cfg.distractors.size, "distractors.size")
        for name in ("table", "background"):
            if getattr(cfg.lighting, name) not in APPEARANCE_MODES:
                raise ValueError(f"eval.perturb.lighting.{name} must be one of "
                                 f"{APPEARANCE_MODES}; got {getattr(cfg.lighting, name)!r}")
        self._nominal: dict[str, Any] | None = None
        self.last: dict[str, Any] = {}

    # -- nominal scene ------------------------------------------------------------------
    def _snapshot(self, model: Any, data: Any) -> dict[str, Any]:
        table = _body_geoms(model, self.facts.table_bodies, "table")
        background = _body_geoms(model, self.facts.background_bodies, "background")
        background = [g for g in background if not self._is_distractor(model, g)]
        scene = [g for g in range(model.ngeom)
                 if g not in background and not self._is_distractor(model, g)]
        support = support_surfaces(model, data, scene, set(table))
        keep_out = [g for g in scene if g not in table and g not in support]
        head = model.vis.headlight
        return {
            "cams": {name: camera_id(model, name) for name in self.cameras},
            "cam_poses": ({name: world_pose(model, camera_id(model, name)) for name in self.cameras}
                          if camera_active(self.cfg) else None),
            "light": {f: np.array(getattr(model, f)) for f in
                      ("light_diffuse", "light_specular", "light_ambient", "light_dir")},
            "head": (np.array(head.ambient), np.array(head.diffuse), np.array(head.specular)),
            "matid": np.array(model.geom_matid), "rgba": np.array(model.geom_rgba),
            "table": table, "background": background, "keep_out": keep_out,
            "support": support,
        }

    def _is_distractor(self, model: Any, geom: int) -> bool:
        return int(model.geom_bodyid[geom]) in self.distractor_bodies

    def _restore(self, model: Any, nominal: dict[str, Any]) -> None:
        for f, v in nominal["light"].items():
            getattr(model, f)[...] = v
        head = model.vis.headlight
        head.ambient, head.diffuse, head.specular = (np.array(v) for v in nominal["head"])
        model.geom_matid[...] = nominal["matid"]
        model.geom_rgba[...] = nominal["rgba"]
        for name, pose in (nominal["cam_poses"] or {}).items():
            set_world_pose(model, nominal["cams"][name], *pose)

    # -- the draws ----------------------------------------------------------------------
    def _shift_cameras(self, model: Any, nominal: dict[str, Any],
                       rng: np.random.Generator) -> dict[str, Any]:
        c = self.cfg.camera
        shifts = {}
        for name in self.cameras:  # in order: the first camera draws first
            az, el, dist = (rng.uniform(*_range(getattr(c, n), f"camera.{n}"))
                            for n in ("azimuth", "elevation", "distance"))
            pos, rot = nominal["cam_poses"][name]
            shifts[name] = orbit(pos, rot, self.centre, az, el, dist)
            set_world_pose(model, nominal["cams"][name], *shifts[name].apply(pos, rot))
        return shifts

    def _light(self, model: Any, nominal: dict[str, Any], rng: np.random.Generator):
        li = self.cfg.lighting
        scale = rng.uniform(*_range(li.intensity, "lighting.intensity"))
        tint = 1.0 + rng.uniform(-li.color, li.color, 3) if li.color else np.ones(3)
        gain = np.clip(scale * tint, 0.0, None)
        for f in ("light_diffuse", "light_specular", "light_ambient"):
            getattr(model, f)[...] = np.clip(nominal["light"][f] * gain, 0.0, 1.0)
        head = model.vis.headlight
        amb, dif, spec = nominal["head"]
        head.ambient, head.diffuse, head.specular = (np.clip(v * gain, 0, 1) for v in
                                                     (amb, dif, spec))
        if li.direction:
            for i in range(model.nlight):
                d = nominal["light"]["light_dir"][i]
                axis = np.cross(d, rng.standard_normal(3))
                angle = np.deg2rad(rng.uniform(0, li.direction))
                model.light_dir[i] = axis_rotation(axis, angle) @ d
        records = {"intensity": float(scale), "tint": tint.tolist()}
        for part in ("table", "background"):
            mode = getattr(li, part)
            if mode == "none":
                continue
            geoms = nominal[part]
            if mode == "color":
                colour = np.append(rng.uniform(0.0, 1.0, 3), 1.0)
                for g in geoms:
                    model.geom_matid[g] = -1
                    model.geom_rgba[g] = colour
                records[part] = colour.tolist()
            else:  # another of the scene's own materials (textures already on the GPU)
                own = {int(nominal["matid"][g]) for g in geoms}
                choices = [m for m in range(model.nmat) if m not in own] or list(range(model.nmat))
                mat = int(choices[int(rng.integers(len(choices)))])
                for g in geoms:
                    model.geom_matid[g] = mat
                records[part] = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MATERIAL, mat)
        return records

    def _paths(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Object -> goal segments of a MetaWorld task (empty for other suites)."""
        raw = getattr(gym_env_of(self.parent), "unwrapped", None) if self.parent else None
        goal = getattr(raw, "_target_pos", None)
        get_objects = getattr(raw, "_get_pos_objects", None)
        if goal is None or get_objects is None:
            return []
        objects = np.asarray(get_objects(), dtype=np.float64).reshape(-1, 3)
        return [(o, np.asarray(goal, dtype=np.float64)) for o in objects]

    # -- TorchRL hooks ------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        model, data = find_mujoco_sim(self)
        if self._nominal is None:
            self._nominal = self._snapshot(model, data)
        nominal = self._nominal
        self._restore(model, nominal)
        rng = episode_rng(self, self.cfg.seed, "scene")
        last: dict[str, Any] = {}
        if camera_active(self.cfg):
            last["cameras"] = self._shift_cameras(model, nominal, rng)
            last["camera"] = last["cameras"][self.cameras[0]]
        if lighting_active(self.cfg):
            last["lights"] = self._light(model, nominal, rng)
        if self.distractor_bodies:
            f, d = self.facts, self.cfg.distractors
            last["distractors"] = place_distractors(
                model, data, self.distractor_bodies, rng, region=(f.table_low, f.table_high),
                table_z=f.table_z, size=_range(d.size, "distractors.size"),
                clearance=d.clearance, keep_out=nominal["keep_out"], paths=self._paths(),
                support=nominal["support"], max_raise=f.max_raise)
        update_positions(model, data)
        self.last = last
        return tensordict_reset

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict

    def __repr__(self) -> str:
        camera = self.cameras[0] if len(self.cameras) == 1 else self.cameras
        return f"{type(self).__name__}(camera={camera!r}, seed={self.cfg.seed})"
