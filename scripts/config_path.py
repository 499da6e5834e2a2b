"""Follow a recipe's config through the code: which modules it passes, how often it climbs
back up to a higher layer, how often it returns to a module it already left.

    python scripts/config_path.py             # the quickstart recipe, tiny sizes, 1 epoch
    python scripts/config_path.py --show      # also the path itself

It runs ``recipes/bc_metaworld.py``'s ``main`` on the quickstart preset shrunk to a few
steps (demos are collected first, outside the trace) under ``sys.setprofile`` and records
every call into a ``lift3d_rl`` function that receives a config: an argument that is a
dataclass of :mod:`lift3d_rl.config` (whatever its copy or resolved form) or an OmegaConf
``DictConfig``; calls inside :mod:`lift3d_rl.config` itself (the config's own methods)
are left out. Consecutive calls in one module count once. A *climb* is a step from a
module to one of a higher layer (tests/test_architecture.py's LAYERS); a *return* is a step
into a module the path already left. Only the main thread is traced (evaluation workers run
in their own processes).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import sys
import tempfile
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TINY = [
    "env.image_size=128", "env.num_points=256", "env.max_episode_steps=40",
    "data.train_episodes=2", "data.val_episodes=1", "data.min_success_steps=0",
    "policy.encoder.num_tokens=16", "policy.encoder.knn=8", "policy.head.hidden=[32]",
    "optim.max_steps=3", "optim.epochs=1", "optim.batch_size=8",
    "eval.episodes=2", "eval.videos=0", "logger.backend=none",
]


def _is_config(value: object) -> bool:
    from omegaconf import DictConfig

    if isinstance(value, DictConfig):
        return True
    return (dataclasses.is_dataclass(value) and not isinstance(value, type)
            and type(value).__module__.startswith("lift3d_rl.config"))


def trace(fn, *args):
    path: list[str] = []

    def profile(frame, event, arg):
        if event != "call":
            return
        name = frame.f_globals.get("__name__", "")
        # the config's own methods (its module) are not the config travelling
        if not name.startswith("lift3d_rl") or name.startswith("lift3d_rl.config"):
            return
        code = frame.f_code
        n = code.co_argcount + code.co_kwonlyargcount
        local = frame.f_locals
        if any(_is_config(local.get(v)) for v in code.co_varnames[:n]):
            if not path or path[-1] != name:
                path.append(name)

    sys.setprofile(profile)
    try:
        fn(*args)
    finally:
        sys.setprofile(None)
    return path


def measure(path: list[str]) -> dict:
    sys.path.insert(0, str(REPO / "tests"))
    import test_architecture as contract

    climbs = sum(1 for a, b in zip(path, path[1:], strict=False)
                 if (contract._layer(b) or 0) > (contract._layer(a) or 0))
    seen: set[str] = set()
    returns = 0
    for i, m in enumerate(path):
        if m in seen and (i == 0 or path[i - 1] != m):
            returns += 1
        seen.add(m)
    entries = Counter(path)
    return {"steps": len(path), "modules": len(seen), "climbs": climbs, "returns": returns,
            "most_entered": entries.most_common(8)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--show", action="store_true", help="print the path too")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(REPO / "src"))
    from hydra import compose, initialize_config_dir

    from lift3d_rl.config import register_configs
    from lift3d_rl.data import ensure_demos
    from lift3d_rl.training.run import as_bc_config

    spec = importlib.util.spec_from_file_location("bc_metaworld", REPO / "recipes/bc_metaworld.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    register_configs()
    with tempfile.TemporaryDirectory() as tmp:
        over = [*TINY, f"data.root={tmp}/demos", f"run_dir={tmp}/run"]
        with initialize_config_dir(str(REPO / "recipes/conf"), version_base="1.3"):
            cfg = compose("quickstart", overrides=over)
        bc = as_bc_config(cfg)
        ensure_demos(bc.env, bc.data, progress=False)
        path = trace(recipe.main, cfg)
    result = measure(path)
    if args.show:
        for m in path:
            print("   ", m)
    for k, v in result.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
