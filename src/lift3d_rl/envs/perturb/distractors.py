"""Distractor objects: primitive shapes added to a MuJoCo scene with ``mujoco.MjSpec``.

:func:`add_distractor_slots` recompiles the env's model from its XML with ``count`` extra
static bodies (one geom each, ``contype = conaffinity = 0``: seen by the cameras, felt by
nothing) appended after every existing body, so every id of the task's own bodies, joints,
geoms and sites is unchanged, ``qpos`` keeps its layout, and the physics is the same
(:func:`place_distractors` then moves, reshapes and recolours them per episode).
Model fields the env changed after loading its XML (MetaWorld's mocap welds, Adroit's
actuator gains) are carried over to the new model.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["DISTRACTOR_PREFIX", "SHAPES", "add_distractor_slots", "distractor_geoms",
           "place_distractors"]

DISTRACTOR_PREFIX = "lift3d_distractor"
SHAPES = ("box", "sphere", "cylinder", "capsule", "ellipsoid")
_PARK = np.array([0.0, 0.0, -5.0])  # below the floor, outside every crop box


def _model_arrays(model: Any) -> dict[str, np.ndarray]:
    out = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        try:
            value = getattr(model, name)
        except Exception:  # noqa: BLE001  (some properties raise on access)
            continue
        if isinstance(value, np.ndarray):
            out[name] = value
    return out


def add_distractor_slots(raw: Any, count: int) -> list[int]:
    """Rebuild ``raw``'s model (a gymnasium ``MujocoEnv``) with ``count`` distractor bodies.

    Call it before the env renders or resets (the new ``model``/``data`` replace the old).

    Returns:
        The new bodies' ids.

    Raises:
        ValueError: the env has no XML file (``fullpath``) to rebuild from.
        RuntimeError: the rebuilt model's degrees of freedom differ (not expected).
    """
    import mujoco

    path = getattr(raw, "fullpath", None)
    if not path:
        raise ValueError(f"{type(raw).__name__} has no `fullpath` XML to add distractors to")
    old_model, old_data = raw.model, raw.data
    fresh = mujoco.MjModel.from_xml_path(path)
    spec = mujoco.MjSpec.from_file(path)
    for i in range(count):
        body = spec.worldbody.add_body(name=f"{DISTRACTOR_PREFIX}{i}", pos=_PARK)
        body.add_geom(name=f"{DISTRACTOR_PREFIX}{i}_geom", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[0.03, 0.03, 0.03], rgba=[0.8, 0.2, 0.2, 1.0], contype=0,
                      conaffinity=0, group=0, mass=0.1)
    model = spec.compile()
    if (model.nq, model.nv, model.nu, model.nmocap) != (
            old_model.nq, old_model.nv, old_model.nu, old_model.nmocap):
        raise RuntimeError("adding distractor bodies changed the model's degrees of freedom")
    # Carry over what the env changed after loading (arrays that differ from a fresh load).
    new_arrays, old_arrays, fresh_arrays = (_model_arrays(m) for m in (model, old_model, fresh))
    for name, old in old_arrays.items():
        ref = fresh_arrays.get(name)
        if ref is None or ref.shape != old.shape or np.array_equal(ref, old):
            continue
        new = new_arrays[name]
        if new.shape == old.shape:
            new[...] = old
        elif new.ndim and new.shape[1:] == old.shape[1:] and new.shape[0] >= old.shape[0]:
            new[: old.shape[0]] = old  # per-body/geom arrays: the old entities come first
    for field in ("opt", "vis", "stat"):
        for attr in dir(getattr(old_model, field)):
            if attr.startswith("_"):
                continue
            try:
                setattr(getattr(model, field), attr, getattr(getattr(old_model, field), attr))
            except (AttributeError, TypeError):
                pass
    data = mujoco.MjData(model)
    for attr in ("qpos", "qvel", "act", "ctrl", "mocap_pos", "mocap_quat", "qacc_warmstart",
                 "qfrc_applied", "xfrc_applied"):
        src = getattr(old_data, attr)
        dst = getattr(data, attr)
        dst[: len(src)] = src
    data.time = old_data.time
    mujoco.mj_forward(model, data)
    raw.model, raw.data = model, data
    renderer = getattr(raw, "mujoco_renderer", None)
    if renderer is not None:  # gymnasium's own renderer (unused by the point-cloud stack)
        renderer.model, renderer.data = model, data
    return [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{DISTRACTOR_PREFIX}{i}")
            for i in range(count)]


def distractor_geoms(model: Any) -> list[int]:
    """Ids of the distractor geoms in ``model`` (empty without distractors)."""
    import mujoco

    out = []
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if name.startswith(DISTRACTOR_PREFIX):
            out.append(g)
    return out


def _half_height(shape: str, size: np.ndarray) -> float:
    return float({"box": size[2], "sphere": size[0], "cylinder": size[1],
                  "capsule": size[0] + size[1], "ellipsoid": size[2]}[shape])


def _footprint(shape: str, size: np.ndarray) -> float:
    """Radius of the smallest sphere around the geom (for the clearance test)."""
    if shape == "box":
        return float(np.linalg.norm(size))
    if shape in ("sphere",):
        return float(size[0])
    if shape == "ellipsoid":
        return float(size.max())
    return float(np.hypot(size[0], size[1]) if shape == "cylinder" else size[0] + size[1])


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = 0.0 if not ab.any() else float(np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def place_distractors(model: Any, data: Any, bodies: Sequence[int], rng: np.random.Generator,
                      *, region: tuple[Sequence[float], Sequence[float]], table_z: float,
                      size: Sequence[float], clearance: float, keep_out: Sequence[int],
                      paths: Sequence[tuple[np.ndarray, np.ndarray]] = (),
                      tries: int = 200) -> list[dict[str, Any]]:
    """Sample shape, size, colour, yaw and a free spot on the table for each distractor.

    A spot is free when the distractor's bounding sphere keeps ``clearance`` from the
    bounding sphere of every geom in ``keep_out`` (the task's objects, at their current
    positions, and the robot) and, in the table plane, from every segment of ``paths``
    (object -> goal: where the task will move things). A distractor without a free spot
    after ``tries`` samples is parked under the floor (the record says ``placed: False``).
    Updates ``data`` (``mj_kinematics``) so the cameras see the new scene.

    Returns:
        One record per distractor: ``shape``, ``size``, ``pos``, ``rgba``, ``placed``.
    """
    import mujoco

    lo, hi = np.asarray(region[0], dtype=np.float64), np.asarray(region[1], dtype=np.float64)
    mujoco.mj_kinematics(model, data)
    spheres = [(np.array(data.geom_xpos[g]), float(model.geom_rbound[g])) for g in keep_out]
    placed: list[tuple[np.ndarray, float]] = []
    records = []
    for body in bodies:
        geom = int(model.body_geomadr[body])
        shape = SHAPES[int(rng.integers(len(SHAPES)))]
        s = rng.uniform(size[0], size[1], 3)
        if shape in ("sphere",):
            s[1:] = s[0]
        elif shape in ("cylinder", "capsule"):
            s[2] = 0.0
        r = _footprint(shape, s)
        z = table_z + _half_height(shape, s)
        rgba = np.append(rng.uniform(0.05, 1.0, 3), 1.0)
        yaw = rng.uniform(0, np.pi)
        pos = None
        for _ in range(tries):
            xy = rng.uniform(lo + r, hi - r)
            p = np.array([xy[0], xy[1], z])
            if all(np.linalg.norm(p - c) > rad + r + clearance for c, rad in spheres + placed) \
                    and all(_segment_distance(p[:2], a[:2], b[:2]) > r + clearance
                            for a, b in paths):
                pos = p
                break
        model.geom_type[geom] = getattr(mujoco.mjtGeom, f"mjGEOM_{shape.upper()}")
        model.geom_size[geom] = s
        model.geom_rbound[geom] = r
        model.geom_rgba[geom] = rgba
        model.body_pos[body] = _PARK if pos is None else pos
        model.body_quat[body] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        if pos is not None:
            placed.append((pos, r))
        records.append({"shape": shape, "size": s.tolist(), "rgba": rgba.tolist(),
                        "pos": (_PARK if pos is None else pos).tolist(),
                        "placed": pos is not None})
    mujoco.mj_kinematics(model, data)
    return records
