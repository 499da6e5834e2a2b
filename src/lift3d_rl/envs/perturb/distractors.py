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

from collections.abc import Collection, Sequence
from typing import Any

import numpy as np

__all__ = ["DISTRACTOR_PREFIX", "FLAT", "PLATE", "SHAPES", "add_distractor_slots",
           "distractor_geoms", "place_distractors", "support_surfaces"]

DISTRACTOR_PREFIX = "lift3d_distractor"
SHAPES = ("box", "sphere", "cylinder", "capsule", "ellipsoid")
_PARK = np.array([0.0, 0.0, -5.0])  # below the floor, outside every crop box
FLAT = 0.06
"""Half-thickness (m) up to which a static, level box is a surface a distractor may stand on."""
PLATE = 0.15
"""Half-width (m) from which a static level plate outside the table body extends the table."""
_LEVEL_TOL = 1e-3  # m: the whole footprint stands on one level
_BELOW = 5e-3  # m: never lower than the table top (not in a task's hole)
_FOOTPRINT = np.array([[i, j] for i in (-1, 0, 1) for j in (-1, 0, 1)], dtype=np.float64)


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


def _carry_over_changes(model: Any, old_model: Any, fresh: Any) -> None:
    """Copy into ``model`` what the env changed in ``old_model`` after loading it: the
    arrays that differ from a ``fresh`` load (the old entities come first in per-body or
    per-geom arrays), and the ``opt``, ``vis`` and ``stat`` settings."""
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
    _carry_over_changes(model, old_model, fresh)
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


def support_surfaces(model: Any, data: Any, candidates: Sequence[int],
                     table: Collection[int] = ()) -> list[int]:
    """The geoms of ``candidates`` a distractor may stand on: boxes of static bodies
    (welded to the world, not mocap), axis-aligned and level, at most :data:`FLAT` thick,
    and either part of the ``table`` or a plate at least ``2 * PLATE`` wide both ways.

    The table top is one; so are raised plates that extend a task's table (MetaWorld's
    pick-out-of-hole plate; hand-insert's table around its hole is its table body). The
    thin boards of a task's fixtures (a drawer case, a button box, a window frame) are
    smaller and stay obstacles.
    """
    import mujoco

    out = []
    for g in candidates:
        body = int(model.geom_bodyid[g])
        if (int(model.geom_type[g]) != mujoco.mjtGeom.mjGEOM_BOX
                or int(model.body_weldid[body]) != 0 or int(model.body_mocapid[body]) >= 0):
            continue
        rot = np.abs(np.asarray(data.geom_xmat[g]).reshape(3, 3))
        if not np.allclose(rot, np.round(rot), atol=1e-6) or rot[2, 2] < 1 - 1e-6:
            continue  # not a signed permutation keeping z: tilted or yawed off the axes
        half = rot @ model.geom_size[g]
        if half[2] <= FLAT and (g in table or min(half[0], half[1]) >= PLATE):
            out.append(g)
    return out


def _surface_boxes(model: Any, data: Any, support: Sequence[int]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """World ``(S, 3)`` centres and half-extents of the support boxes, as placed now."""
    idx = list(support)
    centre = np.asarray(data.geom_xpos[idx], dtype=np.float64).reshape(-1, 3)
    rot = np.abs(np.asarray(data.geom_xmat[idx], dtype=np.float64).reshape(-1, 3, 3))
    size = np.asarray(model.geom_size[idx], dtype=np.float64).reshape(-1, 3)
    return centre, np.einsum("gij,gj->gi", rot, size)


def _surface_tops(boxes: tuple[np.ndarray, np.ndarray], points: np.ndarray) -> np.ndarray:
    """``(P,)`` height of the highest support box above each ``(P, 2)`` point (-inf: none)."""
    centre, half = boxes
    if not len(centre):
        return np.full(len(points), -np.inf)
    inside = (np.abs(points[:, None, :] - centre[None, :, :2]) <= half[None, :, :2]).all(-1)
    return np.where(inside, (centre[:, 2] + half[:, 2])[None, :], -np.inf).max(axis=1)


def _sample_shape(rng: np.random.Generator, size: Sequence[float]
                  ) -> tuple[str, np.ndarray, float]:
    """A random shape, its MuJoCo ``size`` (half-extents in ``size``'s range) and the radius
    of its bounding sphere."""
    shape = SHAPES[int(rng.integers(len(SHAPES)))]
    s = rng.uniform(size[0], size[1], 3)
    if shape in ("sphere",):
        s[1:] = s[0]
    elif shape in ("cylinder", "capsule"):
        s[2] = 0.0
    return shape, s, _footprint(shape, s)


def _set_distractor(model: Any, body: int, shape: str, s: np.ndarray, r: float,
                    rgba: np.ndarray, yaw: float, pos: np.ndarray | None) -> None:
    """Give distractor ``body``'s geom its shape, size and colour, and place it (under the
    floor when ``pos`` is None)."""
    import mujoco

    geom = int(model.body_geomadr[body])
    model.geom_type[geom] = getattr(mujoco.mjtGeom, f"mjGEOM_{shape.upper()}")
    model.geom_size[geom] = s
    model.geom_rbound[geom] = r
    model.geom_rgba[geom] = rgba
    model.body_pos[body] = _PARK if pos is None else pos
    model.body_quat[body] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]


def place_distractors(model: Any, data: Any, bodies: Sequence[int], rng: np.random.Generator,
                      *, region: tuple[Sequence[float], Sequence[float]], table_z: float,
                      size: Sequence[float], clearance: float, keep_out: Sequence[int],
                      paths: Sequence[tuple[np.ndarray, np.ndarray]] = (),
                      support: Sequence[int] | None = None, max_raise: float = 0.0,
                      tries: int = 200) -> list[dict[str, Any]]:
    """Sample shape, size, colour, yaw and a free spot on the table for each distractor.

    A spot is free when the distractor's bounding sphere keeps ``clearance`` from the
    bounding sphere of every geom in ``keep_out`` (the task's objects, at their current
    positions, and the robot) and, in the table plane, from every segment of ``paths``
    (object -> goal: where the task will move things). With ``support`` (geoms from
    :func:`support_surfaces`, not in ``keep_out``) the distractor stands on the highest
    support surface under it, which must cover its whole footprint at one level between
    ``table_z`` and ``table_z + max_raise`` (so never in a hole, never on a shelf); without,
    on a flat table top at ``table_z``. A distractor without a free spot after ``tries``
    samples is parked under the floor (the record says ``placed: False``).
    Updates ``data`` (``mj_kinematics``) so the cameras see the new scene.

    Returns:
        One record per distractor: ``shape``, ``size``, ``pos``, ``rgba``, ``placed``,
        ``support_z`` (the height of the surface it stands on; None when not placed).
    """
    import mujoco

    lo, hi = np.asarray(region[0], dtype=np.float64), np.asarray(region[1], dtype=np.float64)
    mujoco.mj_kinematics(model, data)
    spheres = [(np.array(data.geom_xpos[g]), float(model.geom_rbound[g])) for g in keep_out]
    boxes = _surface_boxes(model, data, support) if support is not None else None
    placed: list[tuple[np.ndarray, float]] = []
    records = []
    for body in bodies:
        shape, s, r = _sample_shape(rng, size)
        rgba = np.append(rng.uniform(0.05, 1.0, 3), 1.0)
        yaw = rng.uniform(0, np.pi)
        pos, support_z = None, None
        for _ in range(tries):
            xy = rng.uniform(lo + r, hi - r)
            level = table_z
            if boxes is not None:
                tops = _surface_tops(boxes, xy + r * _FOOTPRINT)
                level = float(tops[4])  # under the centre
                if (not np.isfinite(tops).all() or np.ptp(tops) > _LEVEL_TOL
                        or not table_z - _BELOW <= level <= table_z + max_raise):
                    continue
            p = np.array([xy[0], xy[1], level + _half_height(shape, s)])
            if all(np.linalg.norm(p - c) > rad + r + clearance for c, rad in spheres + placed) \
                    and all(_segment_distance(p[:2], a[:2], b[:2]) > r + clearance
                            for a, b in paths):
                pos, support_z = p, level
                break
        _set_distractor(model, body, shape, s, r, rgba, yaw, pos)
        if pos is not None:
            placed.append((pos, r))
        records.append({"shape": shape, "size": s.tolist(), "rgba": rgba.tolist(),
                        "pos": (_PARK if pos is None else pos).tolist(),
                        "placed": pos is not None, "support_z": support_z})
    mujoco.mj_kinematics(model, data)
    return records
