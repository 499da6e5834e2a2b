"""Stage-1 frames rendered in MetaWorld along scripted-expert rollouts (offline source).

For every task, seeded layouts are rolled out with the task's scripted expert (through
:class:`lift3d_rl.envs.MetaWorldGym`, the same seeded-layout wrapper the point-cloud
envs use; physics only, about 1 ms a step). One state is picked at random from every
block of ``frames.every`` steps (the paper samples 1 frame in 9), and only those states
are rendered, from every camera of ``frames.cameras``:

* **RGB**: the fully lit frame (shadows, reflections, MSAA: ``frames.fast_rgb=false``,
  as the paper's real-camera images), ``(S, S, 3)`` uint8;
* **depth**: MuJoCo's metric z-depth in metres (background pixels come back near the far
  plane; the MAE target clamps them at ``mae.max_depth``);
* **affordance**: MuJoCo's segmentation render mapped to bodies: pixels of the task's
  objects (every body outside the robot, table, walls and mocap, plus goal markers on the
  world body) and of the gripper (the ``hand`` subtree) are ``True``; the arm, table,
  floor and walls are ``False``. Exact and offline: the ``sim`` affordance source.

Frames are upright (cameras mounted upside down are rotated by 180 degrees, as in
:class:`~lift3d_rl.envs.MujocoDepthRender`). The task text of each frame is the task's
description in the benchmark definition (``descriptions`` in ``envs/metaworld.yaml``).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.cameras.pinhole import is_upside_down
from lift3d_rl.config import FramesConfig
from lift3d_rl.data.demos.expert import ScriptedExpert
from lift3d_rl.data.frames.store import (
    block_sample,
    check_frames,
    frames_signature_hash,
    write_frames,
)
from lift3d_rl.data.storage import DatasetError, DatasetMismatchError
from lift3d_rl.envs import (
    CAMERAS,
    METAWORLD_TASKS,
    MetaWorldGym,
    load_benchmark,
    make_raw_metaworld,
)
from lift3d_rl.envs.cameras import camera_id
from lift3d_rl.envs.gl import configure_mujoco_gl

__all__ = [
    "SceneRenderer",
    "affordance_bodies",
    "ensure_sim_frames",
    "render_task_frames",
    "sim_frames_dir",
    "sim_signature",
    "task_descriptions",
]

log = logging.getLogger(__name__)

# World children that are scenery, not task objects (robot, table, retaining wall, mocap).
_SCENE_ROOTS = ("base", "tablelink", "RetainingWall", "mocap")
_GRIPPER_ROOT = "hand"
_SIGNATURE_FIELDS = ("tasks", "cameras", "image_size", "train_episodes", "val_episodes",
                     "every", "seed_start", "val_seed_start", "max_steps", "fast_rgb")


def task_descriptions(benchmark: str = "metaworld") -> dict[str, str]:
    """Task name -> text description, from the benchmark definition's ``descriptions``.

    Raises:
        KeyError: the benchmark file has no ``descriptions`` section.
    """
    data = load_benchmark(benchmark)
    if "descriptions" not in data:
        raise KeyError(f"benchmark {benchmark!r} has no task descriptions")
    return dict(data["descriptions"])


def _subtree(model: Any, root: int) -> set[int]:
    out = {root}
    for body in range(model.nbody):  # parents precede children in MuJoCo's body order
        if int(model.body_parentid[body]) in out and body != 0:
            out.add(body)
    return out


def affordance_bodies(model: Any) -> np.ndarray:
    """``(nbody,)`` bool: the task's object bodies and the gripper of a MetaWorld model.

    Task objects are the subtrees of the world's children other than the robot
    (``base``), the table, the retaining wall and the mocap body; the gripper is the
    ``hand`` subtree (hand, claws, pads). The world body itself is scenery.
    """
    import mujoco

    def body(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

    flags = np.zeros(model.nbody, dtype=bool)
    scene = {body(n) for n in _SCENE_ROOTS} - {-1}
    for child in range(1, model.nbody):
        if int(model.body_parentid[child]) == 0 and child not in scene:
            flags[list(_subtree(model, child))] = True
    hand = body(_GRIPPER_ROOT)
    if hand < 0:
        raise ValueError(f"no {_GRIPPER_ROOT!r} body in the model: not a MetaWorld Sawyer scene")
    flags[list(_subtree(model, hand))] = True
    return flags


class SceneRenderer:
    """Lit RGB, metric depth and an affordance mask of one camera, upright.

    Args:
        model: the MuJoCo model (``unwrap_metaworld(env).model`` ...).
        data: its MuJoCo data (``unwrap_metaworld(env).data``).
        camera: camera name (see :data:`lift3d_rl.envs.CAMERAS`).
        size: square image side in pixels.
        fast_rgb: shadows/reflections/skybox off for the RGB frame (cheaper, less real).

    Call :meth:`close` when done: MuJoCo render contexts left open were seen to corrupt
    the renders of the next env in the process.
    """

    def __init__(self, model: Any, data: Any, camera: str, size: int,
                 fast_rgb: bool = False) -> None:
        import mujoco

        self.model, self.data, self.size = model, data, int(size)
        self.cam = camera_id(model, camera)
        vis = model.vis.global_
        vis.offwidth, vis.offheight = max(int(vis.offwidth), size), max(int(vis.offheight), size)
        configure_mujoco_gl()  # the GL back-end is chosen here, where it is needed
        self.renderer = mujoco.Renderer(model, self.size, self.size)
        if fast_rgb:
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                         mujoco.mjtRndFlag.mjRND_SKYBOX):
                self.renderer.scene.flags[flag] = 0
        bodies = affordance_bodies(model)
        self._geom_aff = bodies[model.geom_bodyid]
        # sites on the world body are goal markers: task-relevant
        self._site_aff = bodies[model.site_bodyid] | (model.site_bodyid == 0)
        self._geom, self._site = int(mujoco.mjtObj.mjOBJ_GEOM), int(mujoco.mjtObj.mjOBJ_SITE)

    def render(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The current state: ``rgb (S, S, 3) uint8, depth (S, S) float32 m, mask (S, S) bool``."""
        r = self.renderer
        r.update_scene(self.data, camera=self.cam)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        seg = r.render()
        r.disable_segmentation_rendering()
        obj, kind = seg[..., 0], seg[..., 1]
        mask = np.zeros(obj.shape, dtype=bool)
        geom, site = kind == self._geom, kind == self._site
        mask[geom] = self._geom_aff[obj[geom]]
        mask[site] = self._site_aff[obj[site]]
        if is_upside_down(self.data.cam_xmat[self.cam].reshape(3, 3)):
            rgb, depth, mask = (np.ascontiguousarray(a[::-1, ::-1]) for a in (rgb, depth, mask))
        return rgb, depth, mask

    def close(self) -> None:
        """Free the GL context (idempotent)."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None


def render_task_frames(task: str, seeds: list[int], cfg: FramesConfig,
                       task_index: int = 0) -> TensorDict:
    """Roll out ``task``'s expert on each layout seed and render the sampled states.

    Args:
        task: MetaWorld task name (without ``-v3``).
        seeds: layout seeds, one episode each.
        cfg: ``cameras``, ``image_size``, ``every``, ``max_steps``, ``fast_rgb``.
        task_index: written under ``task_index``.

    Returns:
        TensorDict ``[N]`` with ``pixels``, ``depth``, ``affordance``, ``task_index``,
        ``episode``, ``frame_index`` and ``seed`` (N = episodes x blocks x cameras).
    """
    raw = make_raw_metaworld(task, seed=seeds[0] if seeds else 0)
    env = MetaWorldGym(raw)
    expert = ScriptedExpert(task)
    renderers = [SceneRenderer(raw.model, raw.data, cam, cfg.image_size, cfg.fast_rgb)
                 for cam in cfg.cameras]
    rows: dict[str, list] = {k: [] for k in ("rgb", "depth", "mask", "ep", "t", "seed")}
    try:
        for episode, seed in enumerate(seeds):
            obs, _ = env.reset(seed=seed)
            picks = set(block_sample(cfg.max_steps, cfg.every, np.random.default_rng(seed)))
            for t in range(cfg.max_steps):
                if t in picks:
                    for renderer in renderers:
                        rgb, depth, mask = renderer.render()
                        for k, v in zip(("rgb", "depth", "mask", "ep", "t", "seed"),
                                        (rgb, depth, mask, episode, t, seed), strict=True):
                            rows[k].append(v)
                action = expert(torch.from_numpy(obs)).numpy()
                obs, *_ = env.step(action)
    finally:
        for renderer in renderers:
            renderer.close()
        env.close()
    n = len(rows["rgb"])

    def column(name: str) -> torch.Tensor:
        return torch.tensor(rows[name], dtype=torch.int64).reshape(n, 1)

    return TensorDict({
        keys.PIXELS: torch.from_numpy(np.stack(rows["rgb"])),
        keys.DEPTH: torch.from_numpy(np.stack(rows["depth"])),
        keys.AFFORDANCE: torch.from_numpy(np.stack(rows["mask"])),
        keys.TASK_INDEX: torch.full((n, 1), task_index, dtype=torch.int64),
        keys.EPISODE: column("ep"), keys.FRAME_INDEX: column("t"), keys.SEED: column("seed"),
    }, batch_size=[n])


def _tasks(cfg: FramesConfig) -> list[str]:
    if cfg.tasks:
        return list(cfg.tasks)
    return list(load_benchmark("metaworld")["tasks"])


def sim_signature(cfg: FramesConfig) -> dict[str, Any]:
    """The FramesConfig fields that determine rendered MetaWorld frames."""
    sig = {k: getattr(cfg, k) for k in _SIGNATURE_FIELDS}
    sig["tasks"] = _tasks(cfg)
    sig["cameras"] = list(cfg.cameras)
    return sig


def sim_frames_dir(cfg: FramesConfig) -> Path:
    """``<frames.root>/metaworld_<S>px_<hash of the signature>``."""
    digest = frames_signature_hash(sim_signature(cfg))
    return Path(cfg.root) / f"metaworld_{cfg.image_size}px_{digest}"


def _validate(cfg: FramesConfig) -> None:
    if cfg.train_episodes < 1 or cfg.val_episodes < 0:
        raise ValueError("need frames.train_episodes >= 1 and frames.val_episodes >= 0; got "
                         f"{cfg.train_episodes} and {cfg.val_episodes}")
    if not cfg.cameras:
        raise ValueError("frames.cameras is empty; e.g. frames.cameras=[corner,corner2]")
    bad = [c for c in cfg.cameras if c not in CAMERAS]
    if bad:
        raise ValueError(f"unknown frames.cameras {bad}; expected some of {list(CAMERAS)}")
    bad = [t for t in _tasks(cfg) if t not in METAWORLD_TASKS]
    if bad:
        raise ValueError(f"unknown frames.tasks {bad}; expected MetaWorld tasks without -v3")
    train_end, val_end = cfg.seed_start + cfg.train_episodes, cfg.val_seed_start + cfg.val_episodes
    if cfg.val_episodes and cfg.seed_start < val_end and cfg.val_seed_start < train_end:
        raise ValueError(f"validation layout seeds {cfg.val_seed_start}..{val_end - 1} overlap "
                         f"the training seeds {cfg.seed_start}..{train_end - 1}; move "
                         "frames.val_seed_start")
    if cfg.max_steps < 1:
        raise ValueError(f"frames.max_steps must be >= 1; got {cfg.max_steps}")


def ensure_sim_frames(cfg: FramesConfig, *, overwrite: bool = False,
                      progress: bool = True) -> Path:
    """Return the rendered frame dataset for ``cfg``, rendering it first if missing.

    Raises:
        DatasetMismatchError: a dataset at the path was built with other settings.
    """
    from tqdm.auto import tqdm

    _validate(cfg)
    path, signature = sim_frames_dir(cfg), sim_signature(cfg)
    if not overwrite and path.exists():
        try:
            check_frames(path, signature, verify=False)
            return path
        except DatasetMismatchError:
            raise
        except DatasetError:
            log.warning("frame dataset %s is incomplete or corrupted; rendering it again", path)
    descriptions = task_descriptions()
    tasks = signature["tasks"]
    missing = [t for t in tasks if t not in descriptions]
    if missing:
        raise ValueError(f"no task description for {missing} in envs/metaworld.yaml")
    splits: dict[str, list[TensorDict]] = {"train": [], "val": []}
    for i, task in enumerate(tqdm(tasks, desc="render frames", disable=not progress)):
        for split, start, count in (("train", cfg.seed_start, cfg.train_episodes),
                                    ("val", cfg.val_seed_start, cfg.val_episodes)):
            if count:
                seeds = list(range(start, start + count))
                splits[split].append(render_task_frames(task, seeds, cfg, task_index=i))
    tds = {k: torch.cat(v, 0) for k, v in splits.items() if v}
    return write_frames(
        path, tds, tasks=[descriptions[t] for t in tasks], source="metaworld",
        signature=signature,
        extra={"task_names": tasks, "frames_config": dataclasses.asdict(cfg),
               "affordance": "MuJoCo segmentation: task objects + gripper (hand subtree)"},
    )
