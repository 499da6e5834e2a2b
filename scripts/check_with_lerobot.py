"""Open lift3d_rl's LeRobot exports with LeRobot's own reader and check every frame.

Two steps, two interpreters (``scripts/check_with_lerobot.sh`` runs both)::

    python3 scripts/check_with_lerobot.py make DIR [LAYOUT...]   # lift3d_rl's env: exports
    "$(scripts/lerobot_venv.sh --print-python)" scripts/check_with_lerobot.py check DIR

``make`` writes a synthetic recording (two episodes, two tasks, a tilted-plane depth map
with a block of missing readings, RGB, 7-D state and action) with
:func:`lift3d_rl.data.lerobot.writer.write_lerobot` in every layout, and the expected
values to ``DIR/expected.npz``. ``check`` (LeRobot's venv; no lift3d_rl import) opens each
one with ``LeRobotDataset(repo_id, root=...)`` -- v2.1 exports after LeRobot's own
``convert_dataset_v21_to_v30`` -- iterates every frame and compares depth (exact for
images, within half a code plus LeRobot's millimetre rounding for 12-bit video), task
text, action, episode index, fps and stats; it prints one line per layout and exits 1 if
any failed.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import traceback
from pathlib import Path

import numpy as np

LAYOUTS = (("v3.0", "png"), ("v3.0", "tiff"), ("v3.0", "video"), ("v3.0", "array"),
           ("v2.1", "png"), ("v2.1", "tiff"), ("v2.1", "video"))
H, W, LENGTHS = 24, 32, (4, 3)
TASKS = ("push the block", "open the drawer")


def make(out: Path, names: list[str]) -> None:
    from lift3d_rl.cameras import CameraCalibration, CameraRig
    from lift3d_rl.data.lerobot.depth import quantize_depth
    from lift3d_rl.data.lerobot.writer import write_lerobot
    from lift3d_rl.data.recordings import RecordedEpisode

    cal = CameraRig((CameraCalibration(name="front", height=H, width=W, fx=30.0, fy=30.0,
                                         cx=(W - 1) / 2, cy=(H - 1) / 2),))
    rng = np.random.default_rng(0)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    episodes, depth_mm, actions, ep_ids, tasks, colour = [], [], [], [], [], []
    for e, n in enumerate(LENGTHS):
        depth = np.stack([0.4 + 0.9 * u / W + 0.5 * v / H + 0.02 * t for t in range(n)])
        depth[:, :3, :5] = 0.0  # no reading
        action = rng.uniform(-1, 1, (n, 7)).astype(np.float32)
        episodes.append(RecordedEpisode(
            index=e, source="synthetic", action=action, task=TASKS[e],
            state=rng.normal(size=(n, 7)).astype(np.float32), depth={"front": depth},
            rgb={"front": rng.integers(0, 255, (n, H, W, 3), dtype=np.uint8)}))
        depth_mm.append(quantize_depth(depth))
        colour.append(episodes[-1].rgb["front"])
        actions.append(action)
        ep_ids += [e] * n
        tasks += [TASKS[e]] * n
    out.mkdir(parents=True, exist_ok=True)
    known = [f"{v}_{f}" for v, f in LAYOUTS]
    if set(names) - set(known):
        sys.exit(f"unknown layouts {sorted(set(names) - set(known))}; choose from {known}")
    for version, fmt in LAYOUTS:
        if names and f"{version}_{fmt}" not in names:
            continue
        write_lerobot(out / f"{version}_{fmt}", episodes, cal, version=version,
                      depth_format=fmt, fps=10)
    np.savez(out / "expected.npz", depth_mm=np.concatenate(depth_mm),
             action=np.concatenate(actions), episode=np.array(ep_ids), task=np.array(tasks),
             rgb=np.concatenate(colour))
    print(f"wrote {len(names or known)} exports to {out}")


def _video_tolerance(mm: np.ndarray, info: dict) -> np.ndarray:
    """Half a 12-bit code at each depth plus LeRobot's rounding to whole millimetres."""
    low, high = info["video.depth_min"], info["video.depth_max"]
    if info["video.use_log"]:
        shift = info["video.shift"]
        step = (mm / 1000 + shift) * (math.log(high + shift) - math.log(low + shift)) / 4095
    else:
        step = np.full(mm.shape, (high - low) / 4095)
    return 0.5 * step * 1000 + 0.5 + 1e-3


def check_one(root: Path, expected: dict) -> str:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info = json.loads((root / "meta/info.json").read_text())
    if info["codebase_version"] == "v2.1":
        from lerobot.scripts.convert_dataset_v21_to_v30 import convert_dataset

        work = root.parent / f"{root.name}.converted"
        shutil.rmtree(work, ignore_errors=True)
        shutil.copytree(root, work)
        convert_dataset(repo_id=f"lift3d_rl/{root.name}", root=work, push_to_hub=False)
        root = work
        info = json.loads((root / "meta/info.json").read_text())
    ds = LeRobotDataset(f"lift3d_rl/{root.name}", root=root)
    key = "observation.images.front_depth"
    feature = info["features"][key]
    assert key in ds.meta.depth_keys, f"{key} is not a depth key to LeRobot"
    assert isinstance(ds.fps, int) and ds.fps == 10, f"fps {ds.fps!r}"
    assert len(ds) == len(expected["episode"]), f"{len(ds)} frames"
    assert ds.meta.stats is not None and {key, "action"} <= set(ds.meta.stats), "stats"
    video = feature["dtype"] == "video"
    worst = 0.0
    for i in range(len(ds)):
        item = ds[i]
        ep, task = int(item["episode_index"]), item["task"]
        assert ep == expected["episode"][i], f"frame {i}: episode {ep}"
        assert task == expected["task"][i], f"frame {i}: task {task!r}"
        np.testing.assert_allclose(item["action"].numpy(), expected["action"][i], atol=1e-6)
        depth = item[key].numpy().reshape(H, W).astype(np.float64)
        truth = expected["depth_mm"][i].astype(np.float64)
        seen = truth > 0
        if video:  # a zero reading is code 0, which LeRobot returns as depth_min
            assert (depth[~seen] <= feature["info"]["video.depth_min"] * 1000 + 1e-3).all()
            err = np.abs(depth[seen] - truth[seen])
            assert (err <= _video_tolerance(truth[seen], feature["info"])).all(), err.max()
        else:
            err = np.abs(depth - truth)
            assert err.max() == 0, f"frame {i}: depth off by {err.max()} mm"
        worst = max(worst, float(err.max()))
        if not video:  # PNG colour: exact (LeRobot returns CHW floats in [0, 1])
            rgb = np.rint(item["observation.images.front"].numpy().transpose(1, 2, 0) * 255)
            assert (rgb == expected["rgb"][i]).all(), f"frame {i}: RGB differs"
    stats_max = float(np.max(ds.meta.stats[key]["max"]))
    kind = "exact"
    if video:
        kind = "12-bit " + ("log" if feature["info"].get("video.use_log") else "linear")
    return (f"{len(ds)} frames, {ds.meta.total_episodes} episodes, fps {ds.fps}, tasks "
            f"{sorted(str(t) for t in set(expected['task']))} ok, depth worst {worst:.2f} mm "
            f"({kind}), depth stats max {stats_max:.0f} mm")


def check(out: Path) -> int:
    import lerobot

    data = np.load(out / "expected.npz")
    expected = {k: data[k] for k in data.files}
    print(f"LeRobot {lerobot.__version__}: LeRobotDataset over lift3d_rl's exports in {out}")
    failed = 0
    names = [f"{v}_{f}" for v, f in LAYOUTS if (out / f"{v}_{f}").is_dir()]
    for name in names:
        try:
            line = check_one(out / name, expected)
            print(f"  OK    {name:12s} {line}")
        except Exception as err:  # report every layout, then fail
            failed += 1
            last = traceback.extract_tb(err.__traceback__)[-1]
            print(f"  FAIL  {name:12s} {type(err).__name__}: {str(err)[:300]} "
                  f"({Path(last.filename).name}:{last.lineno})")
    print(f"{len(names) - failed}/{len(names)} layouts read back by LeRobot")
    return 1 if failed else 0


if __name__ == "__main__":
    if len(sys.argv) < 3 or sys.argv[1] not in ("make", "check"):
        sys.exit("usage: check_with_lerobot.py make DIR [LAYOUT...] | check DIR")
    if sys.argv[1] == "make":
        make(Path(sys.argv[2]), sys.argv[3:])
    else:
        sys.exit(check(Path(sys.argv[2])))
