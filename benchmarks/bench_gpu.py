"""The GPU path, measured: BC step throughput and memory, one paper-protocol run, eval scaling.

    python benchmarks/bench_gpu.py                 # on a GPU box (about 10 minutes on an H100)
    python benchmarks/bench_gpu.py --reduced       # the same code paths CPU-sized (any machine)
    python benchmarks/bench_gpu.py --only step     # one part: step | protocol | eval

1. ``step``: samples/s of the real BC update (``BCUpdater``: BCLoss forward, backward,
   Adam) and peak GPU memory, for Lift3D ViT-B/32 (LoRA and full), Lift3D DINOv2-B/14
   (LoRA), the 2D DINOv2-B/14 baseline (frozen), PointNet and DP3: at batch 16 in fp32,
   bf16 autocast and ``torch.compile``, and at the largest batch that fits (doubling from
   16 until CUDA runs out of memory, fp32 and bf16). Random-init weights (same compute as
   pretrained). ``--reduced``: the tiny backbones, 256 points, at most batch 64, no compile
   (inductor's CPU compile takes minutes).
2. ``protocol``: a short run of the paper protocol on one task (``--config-name paper``:
   ViT-B/32 + LoRA, 1024 points, 224^2, 25 demos, batch 16) for ``--epochs`` epochs with an
   evaluation of 25 rollouts after each, evaluation workers = ``--eval-workers``; prints
   the time of each phase (demo collection, training epoch, evaluation, videos/summary)
   and extrapolates to the full protocol (100 epochs, 10 evaluations).
3. ``ops``: operators dispatched by one BC step of the paper policy (ViT-B/32 + LoRA, batch
   16) on the GPU code path (torch FPS/kNN), split into tokenizer and the rest. Eager
   PyTorch pays a launch per operator (~5-10 us on a fast host), so this count bounds the
   step time from below whatever the GPU, and says what CUDA graphs / compile must remove.
   It runs on any device (counted on CPU here).
4. ``eval``: evaluation env steps/s (policy on the device, envs on CPU workers through
   ``ParallelEnv``) against the number of workers, and the speed-up over one worker.
5. ``modes``: the paper policy's BC step (batch 16) side by side in every execution mode:
   eager fp32, eager bf16, ``compile=true`` (inductor default), the CUDA-graph mode
   (``compile_mode=reduce-overhead``) and CUDA graphs + bf16, each with the token cache
   (the batch carries the cached FPS/kNN index, as training batches do) and live (FPS +
   kNN searched every step: the Triton FPS on CUDA). ``--reduced``: the quickstart
   policy, eager only unless ``--compile-reduced`` (inductor's CPU build takes minutes).

``benchmarks/device_check.sh`` runs the parts the GPU check needs in one command.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import tempfile
import time

from lift3d_rl.envs.gl import configure_mujoco_gl

configure_mujoco_gl()

import torch  # noqa: E402
from bench_encoders import _batch  # noqa: E402
from bench_train import preset  # noqa: E402

from lift3d_rl import metrics as M  # noqa: E402
from lift3d_rl.config import EncoderConfig, EnvConfig, EvalConfig, OptimConfig, PolicyConfig  # noqa: E402,E501
from lift3d_rl.models.policy import count_parameters, make_policy  # noqa: E402
from lift3d_rl.training import BCUpdater, make_loss, make_optimizer  # noqa: E402
from lift3d_rl.training.device import compile_policy  # noqa: E402

FULL = {
    "lift3d clip_vit_b32 lora": dict(name="lift3d", backbone="clip_vit_b32", update="lora"),
    "lift3d clip_vit_b32 full": dict(name="lift3d", backbone="clip_vit_b32", update="full"),
    "lift3d dinov2_vit_b14 lora": dict(name="lift3d", backbone="dinov2_vit_b14", update="lora"),
    "2D dinov2_vit_b14 frozen": dict(name="image_vit", backbone="dinov2_vit_b14",
                                     update="frozen"),
    "pointnet": dict(name="pointnet"),
    "dp3": dict(name="dp3"),
}
REDUCED = {
    "lift3d tiny lora": dict(name="lift3d", backbone="tiny", update="lora", num_tokens=32,
                             knn=16),
    "lift3d tiny full": dict(name="lift3d", backbone="tiny", update="full", num_tokens=32,
                             knn=16),
    "2D tiny frozen": dict(name="image_vit", backbone="tiny", update="frozen"),
    "pointnet": dict(name="pointnet"),
    "dp3": dict(name="dp3"),
}
COMPILED = ("lift3d clip_vit_b32 lora", "lift3d clip_vit_b32 full")  # compile takes ~1 min


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class StepBench:
    """One policy + BCUpdater on a fixed synthetic batch; times ``steps`` updates."""

    def __init__(self, fields: dict, env_cfg: EnvConfig, device: torch.device,
                 precision: str = "fp32", compile: bool = False,
                 compile_mode: str = "default") -> None:
        torch.manual_seed(0)
        self.policy = make_policy(PolicyConfig(encoder=EncoderConfig(**fields)), env_cfg,
                                  action_dim=4, state_dim=4)  # MetaWorld's specs
        self.policy = self.policy.to(device).train()
        self.cached, self.attach = False, None  # token cache on the batch (bench_modes)
        if compile:
            compile_policy(self.policy, compile_mode)
        self.trainable, self.total = count_parameters(self.policy)
        self.in_key = self.policy.encoder.in_keys[0]
        self.env_cfg, self.device = env_cfg, device
        self.update = BCUpdater(make_loss(self.policy),
                                make_optimizer(OptimConfig(lr=1e-4), self.policy.parameters()),
                                precision=precision)

    def run(self, batch: int, steps: int, warmup: int = 2) -> tuple[float, float | None]:
        """(samples/s, peak memory GiB or None on CPU) at ``batch``."""
        td = _batch(self.in_key, batch, self.env_cfg).to(self.device)
        if self.cached:
            self.attach(td, self.policy)
        if self.device.type == "cuda":
            torch.cuda.empty_cache()
            torch.cuda.reset_peak_memory_stats(self.device)
        for i in range(warmup):
            self.update(td, i)
        _sync(self.device)
        times = []
        for i in range(steps):
            t0 = time.perf_counter()
            self.update(td, i)
            _sync(self.device)
            times.append(time.perf_counter() - t0)
        peak = (torch.cuda.max_memory_allocated(self.device) / 2**30
                if self.device.type == "cuda" else None)
        return batch / statistics.median(times), peak

    def largest_batch(self, start: int, cap: int, steps: int) -> tuple[int, float, float | None]:
        """Double the batch from ``start`` until out of memory (or ``cap``)."""
        best = (start, *self.run(start, steps))
        b = start * 2
        while b <= cap:
            try:
                best = (b, *self.run(b, steps))
            except torch.OutOfMemoryError:
                break
            b *= 2
        torch.cuda.empty_cache() if self.device.type == "cuda" else None
        return best


def bench_modes(args, device: torch.device) -> None:
    from lift3d_rl.models.token_cache import attach_token_index

    cfg = preset("quickstart" if args.reduced else "paper")
    cfg.policy.encoder.pretrained = False  # no hub; same compute
    enc = cfg.policy.encoder
    fields = dict(name=enc.name, backbone=enc.backbone, update=enc.update,
                  num_tokens=enc.num_tokens, knn=enc.knn, lora=enc.lora,
                  class_token=enc.class_token)
    env_cfg = EnvConfig(num_points=cfg.env.num_points)
    modes = [("eager fp32", "fp32", None), ("eager bf16", "bf16", None)]
    if not args.reduced or args.compile_reduced:
        modes += [("compile fp32", "fp32", "default"),
                  ("CUDA graphs fp32", "fp32", "reduce-overhead"),
                  ("CUDA graphs bf16", "bf16", "reduce-overhead")]
    print(f"\n== BC step by execution mode: {enc.backbone} {enc.update}, batch 16, "
          f"{env_cfg.num_points} points, {device} (CUDA graphs need CUDA; on CPU that mode "
          "compiles plainly) ==")
    print(f"{'mode':18s} {'tokens':>7s} {'samples/s':>10s} {'peak mem':>12s}  build")
    rates: dict[tuple[str, str], float] = {}
    # each compile of ViT-B takes about a minute: live only where it answers a question
    skip = {("compile fp32", "live"), ("CUDA graphs bf16", "live")}
    for label, precision, mode in modes:
        for cache in ("cached", "live"):
            if (label, cache) in skip:
                continue
            t0 = time.perf_counter()
            bench = StepBench(fields, env_cfg, device, precision, mode is not None,
                              compile_mode=mode or "default")
            bench.cached = cache == "cached"
            bench.attach = attach_token_index
            rate, peak = bench.run(16, args.steps, warmup=3 if mode else 2)
            rates[(label, cache)] = rate
            print(f"{label:18s} {cache:>7s} {rate:10.1f} {_mem(peak)}  "
                  f"({time.perf_counter() - t0:.0f} s incl. build"
                  f"{'/compile' if mode else ''})", flush=True)
            del bench
            if device.type == "cuda":
                torch.cuda.empty_cache()
    base = rates[("eager fp32", "live")]
    print("speed-up over eager fp32 live (today's default step):")
    for (label, cache), r in rates.items():
        print(f"  {label:18s} {cache:>7s} x{r / base:5.2f}")


def _mem(g: float | None) -> str:
    return f"{g:6.2f} GiB" if g is not None else "   n/a (CPU)"


def bench_steps(args, device: torch.device) -> None:
    plan = REDUCED if args.reduced else FULL
    env_cfg = EnvConfig(num_points=256 if args.reduced else 1024,
                        image_size=64 if args.reduced else 224)
    cap = 64 if args.reduced else args.max_batch
    print(f"\n== BC step, {env_cfg.num_points} points / {env_cfg.image_size}^2, {device} ==")
    print(f"{'policy':28s} {'trainable':>11s} {'mode':>14s} {'batch':>6s} {'samples/s':>10s} "
          f"{'peak mem':>12s}")
    for label, fields in plan.items():
        modes = [("fp32", False), ("bf16", False)]
        if label in COMPILED and not args.reduced and not args.no_compile:
            modes.append(("fp32", True))
        for precision, comp in modes:
            t0 = time.perf_counter()
            bench = StepBench(fields, env_cfg, device, precision, comp)
            rate, peak = bench.run(16, args.steps)
            mode = f"{precision}{'+compile' if comp else ''}"
            print(f"{label:28s} {bench.trainable:11,d} {mode:>14s} {16:6d} {rate:10.1f} "
                  f"{_mem(peak)}  ({time.perf_counter() - t0:.0f} s incl. build"
                  f"{'/compile' if comp else ''})", flush=True)
            if not comp:
                b, rate, peak = bench.largest_batch(16, cap, max(2, args.steps // 2))
                print(f"{'':28s} {'':11s} {mode:>14s} {b:6d} {rate:10.1f} {_mem(peak)}  "
                      f"(largest batch{' that fits' if device.type == 'cuda' else ' tried'})",
                      flush=True)
            del bench


def bench_protocol(args, device: torch.device) -> dict[str, float]:
    from lift3d_rl.data import ensure_demos
    from lift3d_rl.training import train
    from lift3d_rl.training.logger import read_metrics_csv

    cfg = preset("quickstart" if args.reduced else "paper")
    cfg.policy.encoder.pretrained = False  # no hub here; same compute
    cfg.device, cfg.logger.backend = str(device), "none"
    cfg.optim.epochs, cfg.eval.every_epochs = args.epochs, 1
    cfg.eval.num_envs, cfg.eval.parallel = args.eval_workers, args.eval_workers > 1
    cfg.eval.videos = 1
    cfg.data.root = args.data_root
    if args.reduced:
        cfg.env.max_episode_steps = 50
        cfg.data.train_episodes, cfg.data.val_episodes, cfg.data.min_success_steps = 2, 1, 0
        cfg.eval.episodes = 4
    print(f"\n== paper protocol, {cfg.env.task}/{cfg.env.camera}, {cfg.policy.encoder.backbone} "
          f"{cfg.policy.encoder.update}, {args.epochs} epoch(s), {cfg.eval.episodes} rollouts "
          f"per evaluation, {cfg.eval.num_envs} eval workers, {device} ==")
    t0 = time.perf_counter()
    ensure_demos(cfg.env, cfg.data, progress=False)
    collect_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        cfg.run_dir = os.path.join(tmp, "run")
        t0 = time.perf_counter()
        summary = train(cfg)
        total_s = time.perf_counter() - t0
        rows = read_metrics_csv(os.path.join(cfg.run_dir, "metrics.csv"))
    epoch_s = statistics.median(r[M.TIME_EPOCH] for r in rows)
    evals = [r[M.TIME_EVAL] for r in rows if M.TIME_EVAL in r]
    # persistent workers: the first evaluation starts them, the later ones reuse them
    first_s, later_s = evals[0], statistics.median(evals[1:] or evals)
    eval_s = statistics.median(evals)
    sps = statistics.median(r[M.TIME_TRAIN_SAMPLES_PER_S] for r in rows)
    steps_s = statistics.median(r[M.EVAL_ENV_STEPS_PER_S] for r in rows
                                if M.EVAL_ENV_STEPS_PER_S in r)
    rest_s = total_s - sum(r[M.TIME_EPOCH] + r.get(M.TIME_EVAL, 0.0) for r in rows)
    print(f"  demo collection {collect_s:8.1f} s (0 if the dataset existed)")
    print(f"  training epoch  {epoch_s:8.1f} s  ({sps:.0f} samples/s, "
          f"{summary['steps'] / max(summary['epochs_completed'], 1):.0f} steps/epoch)")
    print(f"  evaluation      {eval_s:8.1f} s  ({steps_s:.0f} env steps/s; first {first_s:.1f} s "
          f"incl. worker start-up, later {later_s:.1f} s)")
    print(f"  set-up, videos, summary {rest_s:6.1f} s")
    full_s = 100 * epoch_s + first_s + 9 * later_s + rest_s
    print(f"  extrapolated full protocol (100 epochs, 10 evaluations): {full_s / 60:.1f} min "
          f"(+ {collect_s / 60:.1f} min demo collection once per task/camera)")
    return {"epoch_s": epoch_s, "eval_s": eval_s, "full_s": full_s}


def bench_ops(args) -> None:
    from tensordict import TensorDict
    from torch.utils._python_dispatch import TorchDispatchMode

    import lift3d_rl.models.tokenizer as tok

    class Count(TorchDispatchMode):
        def __init__(self) -> None:
            super().__init__()
            self.n = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            self.n += 1
            return func(*args, **(kwargs or {}))

    tok.FPS_BACKEND, tok.KNN_BACKEND = "torch", "torch"  # what runs on a GPU
    fields = REDUCED["lift3d tiny lora"] if args.reduced else FULL["lift3d clip_vit_b32 lora"]
    env_cfg = EnvConfig(num_points=256 if args.reduced else 1024)
    bench = StepBench(fields, env_cfg, torch.device("cpu"))
    td = _batch(bench.in_key, 16, env_cfg)
    bench.update(td, 0)  # lazy state (Adam) first
    with Count() as total:
        bench.update(td, 1)
    tokenize = bench.policy.module[0].module  # PointTokenize (normalise + tokenizer)
    with torch.no_grad(), Count() as tokens:
        tokenize(td[bench.in_key])
    print(f"\n== operators per BC step, {fields['backbone']} {fields['update']}, batch 16, "
          f"{env_cfg.num_points} points, GPU code path (torch FPS/kNN) ==")
    print(f"  total {total.n:6d}   tokenizer forward {tokens.n:6d} "
          f"({100 * tokens.n / total.n:.0f} %)   rest {total.n - tokens.n:6d}")
    for us in (5, 10):
        print(f"  launch-bound floor at {us:2d} us/op: {total.n * us / 1000:6.1f} ms/step "
              f"-> {31_250 * total.n * us / 1e6 / 60:5.1f} min for 100 epochs x 313 steps")
    TensorDict()  # (keeps the import used when the model has no TensorDict inputs)


def bench_eval_workers(args, device: torch.device) -> None:
    from lift3d_rl.runs.policy import make_policy_default
    from lift3d_rl.training import evaluate

    cfg = preset("quickstart" if args.reduced else "paper")
    cfg.policy.encoder.pretrained = False
    cfg.env.max_episode_steps = args.eval_steps
    torch.manual_seed(0)
    policy = make_policy_default(cfg).to(device)
    counts = [int(w) for w in args.workers.split(",")]
    print(f"\n== evaluation, policy on {device}, envs on CPU workers, {args.eval_steps}-step "
          f"episodes, {cfg.env.image_size}^2, {cfg.env.num_points} points ==")
    base = None
    for w in counts:
        ecfg = EvalConfig(episodes=w * args.episodes_per_worker, num_envs=w, parallel=w > 1,
                          stop_on_success=False, torch_threads=1)
        t0 = time.perf_counter()
        out = evaluate(policy, cfg.env, dataclasses.replace(ecfg))
        rate = out[M.EVAL_ENV_STEPS_PER_S]
        base = base or rate
        print(f"  workers {w:3d}: {rate:8.1f} env steps/s  x{rate / base:5.2f} vs 1 worker  "
              f"({time.perf_counter() - t0:.0f} s incl. start-up)", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reduced", action="store_true", help="CPU-sized models and runs")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--only", help="comma-separated parts: step,protocol,ops,eval,modes")
    ap.add_argument("--compile-reduced", action="store_true",
                    help="with --reduced: also the compile modes (minutes on a CPU)")
    ap.add_argument("--steps", type=int, default=10, help="timed BC steps per measurement")
    ap.add_argument("--max-batch", type=int, default=4096)
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--epochs", type=int, default=2, help="protocol run epochs")
    ap.add_argument("--eval-workers", type=int, default=None,
                    help="protocol run eval workers (default: 16 on GPU, 2 reduced)")
    ap.add_argument("--data-root", default="data/demos")
    ap.add_argument("--workers", default=None, help="eval scaling worker counts")
    ap.add_argument("--eval-steps", type=int, default=50)
    ap.add_argument("--episodes-per-worker", type=int, default=2)
    args = ap.parse_args()
    args.eval_workers = args.eval_workers or (2 if args.reduced else 16)
    args.workers = args.workers or ("1,2" if args.reduced else "1,2,4,8,16")
    parts = set((args.only or "step,protocol,ops,eval,modes").split(","))
    device = torch.device(args.device)
    if device.type == "cpu":
        torch.set_num_threads(1)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    print(f"device {name}, torch {torch.__version__}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f}{', reduced sizes' if args.reduced else ''}")
    t0 = time.perf_counter()
    if "modes" in parts:
        bench_modes(args, device)
    if "step" in parts:
        bench_steps(args, device)
    if "protocol" in parts:
        bench_protocol(args, device)
    if "ops" in parts:
        bench_ops(args)
    if "eval" in parts:
        bench_eval_workers(args, device)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
