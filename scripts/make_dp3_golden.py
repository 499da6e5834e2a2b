"""Write the golden DP3 replay buffers of ``tests/golden/dp3/`` with DP3's own ``ReplayBuffer``.

3D Diffusion Policy (YanjieZe/3D-Diffusion-Policy) writes its demonstrations with the zarr 2
API; our importer reads them with zarr 3. These buffers are written by DP3's own code, so the
tests check our reader against what DP3 really writes, not against our idea of it. Nothing of
DP3 is copied here: its ``diffusion_policy_3d/common/replay_buffer.py`` is imported from the
checkout you give.

The scene has known geometry (all lengths in metres, in the buffer's frame): a table plane
``z = 0`` and a box standing on it that slides along +x during an episode. Every recorded
point lies on the plane, on the box's top face or on one of its side faces, and carries that
surface's colour (0-255, as DP3 renders colours). ``data/img`` is a top-down view of the
same scene and ``data/depth`` its depth from a camera at ``z = CAMERA_HEIGHT``. The truth
(surfaces, colours, box centres per step, actions, states, episode ends) is written next to
the buffers as ``truth.json``.

Buffers (named after the DP3 scripts whose keys, dtypes and chunking they follow):

* ``metaworld_box_slide.zarr``: like ``third_party/Metaworld/gen_demonstration_expert.py``:
  img uint8, state float32 (9), full_state float32 (39), point_cloud float32 (T, P, 6),
  depth float32, action float32 (4); time chunks of 100; Blosc zstd level 3, byte shuffle;
  episode by episode through ``ReplayBuffer.create_empty_zarr`` + ``add_episode``.
* ``realrobot_box_slide.zarr``: like ``scripts/convert_real_robot_data.py``: point_cloud and
  depth float64, img uint8, action (7) and state (7) float32; built in memory
  (``create_empty_numpy`` + ``add_episode``) and written by ``save_to_path``.
* ``xyz_box_slide.zarr``: xyz-only clouds (T, P, 3), no image, the ReplayBuffer's default
  chunks and compressor.

Each buffer is read back with DP3's ``ReplayBuffer.copy_from_path`` and compared before the
script ends.

Run it in a Python with zarr 2 (DP3's API; not the project's environment)::

    python3 -m venv /opt/lift3d_rl/venvs/dp3-zarr2
    /opt/lift3d_rl/venvs/dp3-zarr2/bin/pip install 'zarr<3' numpy termcolor
    git clone https://github.com/YanjieZe/3D-Diffusion-Policy /tmp/dp3
    /opt/lift3d_rl/venvs/dp3-zarr2/bin/python scripts/make_dp3_golden.py --dp3-repo /tmp/dp3
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "tests" / "golden" / "dp3"
REPLAY_BUFFER = Path("diffusion_policy_3d") / "common" / "replay_buffer.py"

LENGTHS = (6, 8, 7)  # steps per episode
POINTS = 96  # points per cloud: PLANE_POINTS on the table, the rest on the box
PLANE_POINTS = 48
TOP_POINTS = 24
PLANE_HALF = 0.3  # the table covers [-0.3, 0.3]^2
BOX_HALF = (0.06, 0.04, 0.05)  # half extents; the box stands on the table (centre z = 0.05)
BOX_START_X = -0.1  # box centre x at step 0 of every episode
BOX_STEP_X = 0.02  # +x per step
BOX_Y = (-0.05, 0.0, 0.05)  # box centre y per episode
COLOURS = {"plane": (96, 160, 96), "box_top": (230, 200, 40), "box_side": (200, 40, 30)}
IMAGE = 32  # top-down image size (square); pixel (r, c) sees x = -0.3 + (c + 0.5) * 0.6 / 32,
CAMERA_HEIGHT = 1.0  # y = 0.3 - (r + 0.5) * 0.6 / 32; depth = CAMERA_HEIGHT - surface z


def load_replay_buffer(dp3_repo: Path) -> ModuleType:
    """DP3's ``replay_buffer`` module from a checkout (the repository or its inner package)."""
    candidates = [dp3_repo / "3D-Diffusion-Policy" / REPLAY_BUFFER, dp3_repo / REPLAY_BUFFER]
    path = next((p for p in candidates if p.is_file()), None)
    if path is None:
        sys.exit(f"--dp3-repo {dp3_repo}: no {REPLAY_BUFFER} under it or under its "
                 "3D-Diffusion-Policy/ folder; give a checkout of YanjieZe/3D-Diffusion-Policy")
    spec = importlib.util.spec_from_file_location("dp3_replay_buffer", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def box_centre(episode: int, step: int) -> tuple[float, float, float]:
    return (BOX_START_X + BOX_STEP_X * step, BOX_Y[episode], BOX_HALF[2])


def scene_points(rng: np.random.Generator, centre: tuple[float, float, float]) -> np.ndarray:
    """``(POINTS, 6)`` xyz + rgb (0-255): table outside the box's footprint, box top, sides."""
    cx, cy, _ = centre
    hx, hy, hz = BOX_HALF
    plane = []
    while len(plane) < PLANE_POINTS:
        x, y = rng.uniform(-PLANE_HALF, PLANE_HALF, 2)
        if abs(x - cx) > hx or abs(y - cy) > hy:
            plane.append((x, y, 0.0, *COLOURS["plane"]))
    top = [(cx + rng.uniform(-hx, hx), cy + rng.uniform(-hy, hy), 2 * hz, *COLOURS["box_top"])
           for _ in range(TOP_POINTS)]
    sides = []
    for i in range(POINTS - PLANE_POINTS - TOP_POINTS):
        z = rng.uniform(0.0, 2 * hz)
        face = i % 4
        if face < 2:  # x faces
            x, y = cx + (hx if face == 0 else -hx), cy + rng.uniform(-hy, hy)
        else:  # y faces
            x, y = cx + rng.uniform(-hx, hx), cy + (hy if face == 2 else -hy)
        sides.append((x, y, z, *COLOURS["box_side"]))
    return np.asarray(plane + top + sides, dtype=np.float64)


def top_down(centre: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The top-down ``(IMAGE, IMAGE, 3)`` uint8 image and its depth (metres) of the scene."""
    ij = (np.arange(IMAGE) + 0.5) * (2 * PLANE_HALF / IMAGE)
    x = (-PLANE_HALF + ij)[None, :]
    y = (PLANE_HALF - ij)[:, None]
    on_box = (np.abs(x - centre[0]) <= BOX_HALF[0]) & (np.abs(y - centre[1]) <= BOX_HALF[1])
    img = np.where(on_box[..., None], np.asarray(COLOURS["box_top"], np.uint8),
                   np.asarray(COLOURS["plane"], np.uint8))
    depth = np.where(on_box, CAMERA_HEIGHT - 2 * BOX_HALF[2], CAMERA_HEIGHT)
    return img.astype(np.uint8), depth


def episodes() -> list[dict[str, np.ndarray]]:
    """The recorded streams of every episode (float64; each buffer casts as DP3 does)."""
    rng = np.random.default_rng(20250611)
    out = []
    for e, n in enumerate(LENGTHS):
        centres = [box_centre(e, t) for t in range(n)]
        views = [top_down(c) for c in centres]
        t = np.arange(n, dtype=np.float64)
        action = np.stack([np.full(n, BOX_STEP_X), np.zeros(n), 0.01 * t,
                           np.full(n, e - 1.0)], 1)
        state = np.concatenate([np.asarray(centres), t[:, None], np.full((n, 1), e),
                                np.zeros((n, 4))], 1)
        out.append({"point_cloud": np.stack([scene_points(rng, c) for c in centres]),
                    "img": np.stack([v[0] for v in views]),
                    "depth": np.stack([v[1] for v in views]),
                    "action": action, "state": state,
                    "full_state": np.concatenate([state, np.zeros((n, 30))], 1)})
    return out


def _blosc():
    import numcodecs

    return numcodecs.Blosc(cname="zstd", clevel=3, shuffle=1)  # DP3's gen scripts


def _time_chunks(arr: np.ndarray) -> tuple[int, ...]:
    return (100, *arr.shape[1:])  # DP3's gen scripts: 100 steps per chunk


def write_metaworld(rb: ModuleType, path: Path, eps: list[dict[str, np.ndarray]]) -> None:
    import zarr

    buf = rb.ReplayBuffer.create_empty_zarr(storage=zarr.DirectoryStore(str(path)))
    dtypes = {"img": np.uint8, "state": np.float32, "full_state": np.float32,
              "point_cloud": np.float32, "depth": np.float32, "action": np.float32}
    for ep in eps:
        data = {k: ep[k].astype(dt) for k, dt in dtypes.items()}
        buf.add_episode(data, chunks={k: _time_chunks(v) for k, v in data.items()},
                        compressors={k: _blosc() for k in data})


def write_realrobot(rb: ModuleType, path: Path, eps: list[dict[str, np.ndarray]]) -> None:
    buf = rb.ReplayBuffer.create_empty_numpy()
    for ep in eps:
        n = len(ep["action"])
        action7 = np.concatenate([ep["action"][:, :3], np.zeros((n, 3)), ep["action"][:, 3:]], 1)
        buf.add_episode({"img": ep["img"].astype(np.uint8),
                         "point_cloud": ep["point_cloud"].astype(np.float64),
                         "depth": ep["depth"].astype(np.float64),
                         "action": action7.astype(np.float32),
                         "state": ep["state"][:, :7].astype(np.float32)})
    buf.save_to_path(str(path), chunks={k: _time_chunks(v) for k, v in buf.data.items()},
                     compressors={k: _blosc() for k in buf.data})


def write_xyz(rb: ModuleType, path: Path, eps: list[dict[str, np.ndarray]]) -> None:
    import zarr

    buf = rb.ReplayBuffer.create_empty_zarr(storage=zarr.DirectoryStore(str(path)))
    for ep in eps:
        buf.add_episode({"point_cloud": ep["point_cloud"][..., :3].astype(np.float32),
                         "state": ep["state"].astype(np.float32),
                         "action": ep["action"].astype(np.float32)})


WRITERS = {"metaworld_box_slide.zarr": write_metaworld,
           "realrobot_box_slide.zarr": write_realrobot,
           "xyz_box_slide.zarr": write_xyz}


def check_read_back(rb: ModuleType, path: Path, eps: list[dict[str, np.ndarray]]) -> dict:
    """Read ``path`` with DP3's ``copy_from_path``; its arrays must be what was recorded."""
    buf = rb.ReplayBuffer.copy_from_path(str(path))
    ends = np.cumsum(LENGTHS)
    assert np.array_equal(buf.episode_ends[:], ends), (path, buf.episode_ends[:])
    cloud = np.concatenate([e["point_cloud"] for e in eps])
    got = buf["point_cloud"][:]
    assert np.allclose(got, cloud[..., : got.shape[-1]], atol=1e-6), path
    if "img" in buf:
        assert np.array_equal(buf["img"][:], np.concatenate([e["img"] for e in eps])), path
    return {k: {"shape": list(v.shape), "dtype": str(v.dtype)} for k, v in buf.items()}


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dp3-repo", required=True, type=Path,
                   help="a checkout of YanjieZe/3D-Diffusion-Policy (read, never copied)")
    p.add_argument("--out", type=Path, default=OUT, help=f"output folder (default {OUT})")
    args = p.parse_args(argv)
    import zarr

    if int(zarr.__version__.split(".")[0]) >= 3:
        sys.exit(f"zarr {zarr.__version__}: DP3's ReplayBuffer uses the zarr 2 API; run this "
                 "in a venv with pip install 'zarr<3' (see the module docstring)")
    rb = load_replay_buffer(args.dp3_repo)
    eps = episodes()
    args.out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".dp3-golden-", dir=args.out))
    try:
        arrays = {}
        for name, write in WRITERS.items():
            write(rb, stage / name, eps)
            arrays[name] = check_read_back(rb, stage / name, eps)
        truth = {
            "written_by": {"replay_buffer_sha256": sha256(
                next(q for q in (args.dp3_repo / "3D-Diffusion-Policy" / REPLAY_BUFFER,
                                 args.dp3_repo / REPLAY_BUFFER) if q.is_file())),
                "zarr": zarr.__version__, "numpy": np.__version__,
                "script": "scripts/make_dp3_golden.py"},
            "buffers": arrays,
            "episode_ends": np.cumsum(LENGTHS).tolist(),
            "points": POINTS, "plane_points": PLANE_POINTS, "top_points": TOP_POINTS,
            "plane": {"z": 0.0, "half_extent": PLANE_HALF},
            "box": {"half_extents": list(BOX_HALF),
                    "centres": [[list(box_centre(e, t)) for t in range(n)]
                                for e, n in enumerate(LENGTHS)]},
            "colours_0_255": {k: list(v) for k, v in COLOURS.items()},
            "image": {"size": IMAGE, "camera_height": CAMERA_HEIGHT,
                      "pixel_x": "-half_extent + (col + 0.5) * 2 * half_extent / size",
                      "pixel_y": "half_extent - (row + 0.5) * 2 * half_extent / size",
                      "colour": "box_top inside the box footprint, else plane",
                      "depth": "camera_height - surface z"},
            "action": [e["action"].round(8).tolist() for e in eps],
            "state": [e["state"].round(8).tolist() for e in eps],
            "realrobot_action": "action columns 0-2, three zeros, column 3 (7-D)",
            "realrobot_state": "state columns 0-6",
        }
        (stage / "truth.json").write_text(json.dumps(truth, indent=1) + "\n")
        for name in [*WRITERS, "truth.json"]:  # replace only what this script writes
            dst = args.out / name
            if dst.is_dir():
                shutil.rmtree(dst)
            os.replace(stage / name, dst)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    size = sum(f.stat().st_size for f in args.out.rglob("*") if f.is_file())
    print(f"wrote {', '.join(WRITERS)} and truth.json to {args.out} ({size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
