"""Evaluation throughput: where an env step's time goes, and SerialEnv vs ParallelEnv.

    python benchmarks/bench_eval.py                          # 2 workers, 3 interleaved repeats
    python benchmarks/bench_eval.py --workers 1,2,4 --repeats 2 --episodes 8 --steps 50

1. Profile (one process): one env step split into physics, depth render and the rest of
   the transforms, and the policy call at batch 1 and batch N.
2. Side by side, repeated and interleaved (the machine is shared, so each variant's
   median and min-max over repeats are printed): a plain loop over one env, a TorchRL
   ``Collector`` over ``SerialEnv(N)``, over ``ParallelEnv(N)`` as ``evaluate`` builds it
   (``SharedMemoryParallelEnv``: the main process sleeps while workers step; one core per
   worker: 1 torch thread, ``LP_NUM_THREADS=1`` software rendering), the same with
   llvmpipe's default render threads (one per core in every worker), and TorchRL's stock
   ``ParallelEnv`` (main process spin-waits; default render threads): what evaluation
   used before. Ratios are of medians.
3. The scaling curve: ``ParallelEnv(n)`` env steps/s for every ``n`` in ``--workers``
   against one worker (ideal: ``n``x while ``n`` <= cores).
4. Persistent workers (``--evaluations``, default 3): a run's total evaluation wall time
   (start-up included) for that many evaluations, with fresh workers per evaluation (each
   builds and closes its ``ParallelEnv``/``SerialEnv``) against persistent ones
   (:class:`~lift3d_rl.training.eval_workers.EvalWorkers`: built once, rewound), side by
   side, and whether both played identical episodes.

``--parts`` picks the sections (``profile,variants,curve,persistent``; all by default).

Episodes run their full length (no stop at success), so every variant does the same work;
env start-up is excluded from steps/s (it is printed separately).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from lift3d_rl.envs.gl import configure_mujoco_gl

configure_mujoco_gl()

import importlib  # noqa: E402

import torch  # noqa: E402
from bench_train import preset  # noqa: E402
from torchrl.envs import ParallelEnv  # noqa: E402

from lift3d_rl import metrics as M  # noqa: E402
from lift3d_rl.config import EvalConfig  # noqa: E402
from lift3d_rl.envs import make_env  # noqa: E402
from lift3d_rl.runs.policy import make_policy_default  # noqa: E402
from lift3d_rl.training import evaluate  # noqa: E402

ev = importlib.import_module("lift3d_rl.training.evaluate")  # the module (not the function)


def _ms(fn, n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e3


def profile_step(cfg, policy, workers: int, n: int = 30) -> None:
    """Per-component milliseconds of one env step and of the policy call."""
    env = make_env(cfg.env, seed=0)
    td = env.reset()
    render = next(t for t in env.transform if type(t).__name__ == "MujocoDepthRender")
    action = env.action_spec.rand()
    state = {"td": td}

    def step():
        t = state["td"]
        t["action"] = action
        state["td"] = env.step(t)["next"]

    def physics():
        t = state["td"].clone()
        t["action"] = action
        env.base_env.step(t)

    def draw():
        render.render()

    obs = td.select(*policy.in_keys).unsqueeze(0)
    with torch.no_grad():
        p1 = _ms(lambda: policy(obs.clone()), n)
        pn = _ms(lambda: policy(obs.expand(workers).clone()), n)
    total, phys, ren = _ms(step, n), _ms(physics, n), _ms(draw, n)
    env.close()
    print(f"profile (ms per call, 1 process, {torch.get_num_threads()} torch thread(s), "
          f"LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'default')}):")
    print(f"  env step {total:6.2f} = physics {phys:5.2f} + depth render {ren:5.2f} + cloud/FPS/"
          f"rest {max(total - phys - ren, 0):5.2f}")
    print(f"  policy   batch 1 {p1:6.2f}   batch {workers} {pn:6.2f}")


def run_variant(policy, env_cfg, ecfg: EvalConfig, lp_threads: str | None,
                stock: bool = False) -> tuple[float, float]:
    """(rollout env steps/s, seconds incl. start-up) of one evaluation.

    ``lp_threads`` sets ``LP_NUM_THREADS`` for the workers; ``stock`` builds TorchRL's own
    ``ParallelEnv`` instead of :class:`SharedMemoryParallelEnv`.
    """
    before = os.environ.get("LP_NUM_THREADS")
    if lp_threads is not None:  # inherited by the spawned workers
        os.environ["LP_NUM_THREADS"] = lp_threads
    ours = ev.SharedMemoryParallelEnv
    if stock:
        ev.SharedMemoryParallelEnv = ParallelEnv
    try:
        t0 = time.perf_counter()
        out = evaluate(policy, env_cfg, ecfg)
        return out[M.EVAL_ENV_STEPS_PER_S], time.perf_counter() - t0
    finally:
        ev.SharedMemoryParallelEnv = ours
        if lp_threads is not None:
            if before is None:
                os.environ.pop("LP_NUM_THREADS", None)
            else:
                os.environ["LP_NUM_THREADS"] = before


def run_evaluations(policy, env_cfg, ecfg: EvalConfig, count: int, persistent: bool
                    ) -> tuple[float, list]:
    """(total wall seconds incl. start-up, per-evaluation episode records) of ``count``
    evaluations, as a training run does them (fresh or persistent workers)."""
    from lift3d_rl.training.eval_workers import EvalWorkers

    t0 = time.perf_counter()
    episodes = []
    with EvalWorkers(enabled=persistent):
        for _ in range(count):
            episodes.append(evaluate(policy, env_cfg, ecfg)["episodes"])
    return time.perf_counter() - t0, episodes


def bench_persistent(policy, env_cfg, ecfg_of, n: int, count: int, repeats: int) -> None:
    print(f"\n{count} evaluations of a run, total wall time incl. worker start-up "
          f"(median over {repeats} interleaved repeat(s)):")
    for label, e in ((f"ParallelEnv({n})", ecfg_of(num_envs=n, parallel=True)),
                     (f"SerialEnv({n})", ecfg_of(num_envs=n)),
                     ("1 env", ecfg_of(num_envs=1))):  # the quickstart's evaluation
        walls: dict[bool, list[float]] = {False: [], True: []}
        same = True
        for _ in range(repeats):
            ref = None
            for persistent in (False, True):
                w, eps = run_evaluations(policy, env_cfg, e, count, persistent)
                walls[persistent].append(w)
                ref = eps if ref is None else ref
                same &= eps == ref
                print(f"  {label:16s} {'persistent' if persistent else 'fresh':10s} "
                      f"{w:7.1f} s", flush=True)
        fresh, kept = statistics.median(walls[False]), statistics.median(walls[True])
        print(f"  {label:16s} fresh {fresh:7.1f} s   persistent {kept:7.1f} s   ratio "
              f"{fresh / kept:5.2f}x   saved {(fresh - kept) / max(count - 1, 1):5.1f} s per "
              f"later evaluation   identical episodes: {same}")


def _stats(xs: list[float]) -> str:
    return f"{statistics.median(xs):7.1f} (min {min(xs):6.1f}, max {max(xs):6.1f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--workers", default="2", help="comma-separated worker counts; the first "
                    "is used for the side-by-side comparison")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-unpinned", action="store_true",
                    help="skip the default-render-threads and stock ParallelEnv variants")
    ap.add_argument("--evaluations", type=int, default=3,
                    help="evaluations per run in the persistent-workers comparison")
    ap.add_argument("--parts", default="profile,variants,curve,persistent",
                    help="comma-separated sections to run")
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    counts = [int(w) for w in args.workers.split(",")]
    n = counts[0]
    cfg = preset("quickstart")
    cfg.env.max_episode_steps = args.steps
    torch.manual_seed(0)
    torch.set_num_threads(1)
    policy = make_policy_default(cfg)
    print(f"{args.episodes} rollouts x {args.steps} steps, task {cfg.env.task}, "
          f"{cfg.env.image_size}px, {cfg.env.num_points} points, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}")
    if "profile" in parts:
        profile_step(cfg, policy, n)

    def ecfg(**kw) -> EvalConfig:
        return EvalConfig(episodes=args.episodes, stop_on_success=False, torch_threads=1, **kw)

    if "persistent" in parts:
        bench_persistent(policy, cfg.env, ecfg, n, args.evaluations, args.repeats)
    if "variants" not in parts and "curve" not in parts:
        return

    variants = {
        "plain loop (1 env)": (ecfg(mode="loop", num_envs=1), None),  # (cfg, LP threads[, stock])
        f"Collector + SerialEnv({n})": (ecfg(num_envs=n), None),
        f"Collector + ParallelEnv({n})": (ecfg(num_envs=n, parallel=True), None),
    }
    if not args.no_unpinned:
        cores = str(os.cpu_count())
        variants["  ... llvmpipe default threads"] = (ecfg(num_envs=n, parallel=True), cores)
        variants[f"  stock ParallelEnv({n}) (spin-wait)"] = (ecfg(num_envs=n, parallel=True),
                                                             cores, True)
    rates: dict[str, list[float]] = {k: [] for k in variants}
    walls: dict[str, list[float]] = {k: [] for k in variants}
    # interleaved: slow phases of a shared machine hit all
    for _ in range(args.repeats if "variants" in parts else 0):
        for name, (e, lp, *stock) in variants.items():
            r, w = run_variant(policy, cfg.env, e, lp, *stock)
            rates[name].append(r)
            walls[name].append(w)
            print(f"  repeat {len(rates[name])}: {name:32s} {r:7.1f} env steps/s ({w:.0f} s)",
                  flush=True)
    if "variants" in parts:
        print(f"env steps/s in rollouts, median over {args.repeats} interleaved repeats:")
        for name in variants:
            print(f"  {name:32s} {_stats(rates[name])}   incl. start-up "
                  f"{statistics.median(walls[name]):6.1f} s")
        med = {k: statistics.median(v) for k, v in rates.items()}
        serial = med[f"Collector + SerialEnv({n})"]
        for name in variants:
            print(f"ratio {name:32s} / SerialEnv({n}) = {med[name] / serial:5.2f}")

    if len(counts) > 1 and "curve" in parts:
        curve = {}
        for w in sorted(set(counts) | {1}):
            curve[w] = statistics.median(
                run_variant(policy, cfg.env, ecfg(num_envs=w, parallel=w > 1), None)[0]
                for _ in range(args.repeats))
        print("scaling curve (ParallelEnv(n), rollout env steps/s, speed-up vs 1 worker):")
        for w, r in curve.items():
            print(f"  n={w:3d} {r:7.1f}  x{r / curve[1]:5.2f}")


if __name__ == "__main__":
    main()
