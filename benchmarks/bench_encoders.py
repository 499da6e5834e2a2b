"""Training throughput and parameter counts of every encoder, side by side in one run.

For each encoder a full policy is built with ``make_policy`` (encoder + the default MLP
head) and trained on a fixed random batch (``--batch`` 16, 1024 points or 224x224 RGB):
forward, MSE on the action, backward, Adam step. The encoders are stepped round-robin
(one step each per round, ``--steps`` rounds after a warm-up step), so a change in machine
load affects every encoder alike. Reported: training samples per second of the fastest
step (the one least disturbed by other processes; the median is printed too), and the
encoder's and the policy's parameter counts. ViT-B-sized encoders take seconds per step on
a 2-core CPU, so they form a second round-robin group of ``--full-steps`` rounds
(``--full``).

``--render`` also times the lit RGB camera render at ``--image-size`` with the default
visuals against ``env.fast_rgb`` (shadows, reflections, skybox and MSAA off), on a real
MetaWorld scene, and writes both frames as PNG to ``--out`` for a visual comparison.

Usage::

    python benchmarks/bench_encoders.py                  # the CPU-sized encoders
    python benchmarks/bench_encoders.py --full --render  # + ViT-B/ResNet-50 sizes, RGB timing
    python benchmarks/bench_encoders.py --only pointnet,dp3_encoder --steps 20
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from lift3d_rl import keys
from lift3d_rl.config import EncoderConfig, EnvConfig, LoRAConfig, PolicyConfig
from lift3d_rl.envs import resolve_env_config
from lift3d_rl.models.policy import count_parameters, make_policy

# label -> EncoderConfig fields; the CPU-sized set, then the paper-sized one.
SMALL: dict[str, dict] = {
    "pointnet": dict(name="pointnet"),
    "pointnet_lite": dict(name="pointnet_lite"),
    "pointnet2": dict(name="pointnet2"),
    "dp3_encoder": dict(name="dp3_encoder"),
    "lift3d/tiny": dict(name="lift3d", backbone="tiny", update="full"),
    "image_vit/tiny": dict(name="image_vit", backbone="tiny", update="full"),
    "r3m/tiny": dict(name="r3m", backbone="tiny", update="full"),
    "vc1/tiny": dict(name="vc1", backbone="tiny", update="full"),
}
# the paper preset's LoRA (official stage 2): separate rank-2 q/k/v adapters + extra tensors
PAPER_LORA = LoRAConfig(rank=2, alpha=1.0, rslora=True, dropout=0.25, targets="qkv_separate",
                        train_extra=["qkv_bias", "cls_token", "cls_pos", "norm"])
FULL: dict[str, dict] = {
    "lift3d/clip_vit_b32 lora": dict(name="lift3d", backbone="clip_vit_b32", update="lora"),
    "lift3d/clip_vit_b32 paper-lora": dict(name="lift3d", backbone="clip_vit_b32", update="lora",
                                           lora=PAPER_LORA, class_token="new"),
    "image_vit/clip_vit_b32 frozen": dict(
        name="image_vit", backbone="clip_vit_b32", update="frozen"
    ),
    "image_vit/clip_vit_b32 lora": dict(name="image_vit", backbone="clip_vit_b32", update="lora"),
    "image_vit/dinov2_vit_b14 frozen": dict(
        name="image_vit", backbone="dinov2_vit_b14", update="frozen"
    ),
    "r3m/resnet50 frozen": dict(name="r3m", backbone="resnet50", update="frozen"),
    "vc1/vit_b16 frozen": dict(name="vc1", backbone="vit_b16", update="frozen"),
}


def _batch(in_key, batch: int, env_cfg: EnvConfig) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    if in_key == keys.PIXELS:
        s = env_cfg.image_size
        obs = torch.randint(0, 256, (batch, s, s, 3), generator=g, dtype=torch.uint8)
    else:
        box = resolve_env_config(env_cfg)  # the suite's workspace box
        low, high = torch.tensor(box.crop_low), torch.tensor(box.crop_high)
        obs = low + (high - low) * torch.rand(batch, env_cfg.num_points, 3, generator=g)
    return TensorDict(
        {
            in_key: obs,
            keys.ROBOT_STATE: torch.rand(batch, 4, generator=g),
            keys.ACTION: torch.rand(batch, 4, generator=g) * 2 - 1,
        },
        batch_size=[batch],
    )


class Trainee:
    """A fresh policy, its Adam optimiser and a fixed batch; :meth:`step` times one update."""

    def __init__(self, fields: dict, env_cfg: EnvConfig, batch: int) -> None:
        torch.manual_seed(0)
        self.policy = make_policy(PolicyConfig(encoder=EncoderConfig(**fields)), env_cfg,
                                  action_dim=4, state_dim=4).train()  # MetaWorld's specs
        self.trainable, self.total = count_parameters(self.policy)
        self.encoder_total = count_parameters(self.policy.encoder)[1]
        params = [p for p in self.policy.parameters() if p.requires_grad]
        self.opt = torch.optim.Adam(params, lr=1e-4)
        self.td = _batch(self.policy.encoder.in_keys[0], batch, env_cfg)
        self.batch = batch
        self.times: list[float] = []

    def step(self, record: bool = True) -> None:
        t0 = time.perf_counter()
        self.opt.zero_grad(set_to_none=True)
        out = self.policy(self.td.exclude(keys.ACTION))
        torch.nn.functional.mse_loss(out[keys.ACTION], self.td[keys.ACTION]).backward()
        self.opt.step()
        if record:
            self.times.append(time.perf_counter() - t0)

    def result(self) -> dict:
        step_s = min(self.times)  # the least-disturbed step (timeit's rule on a shared CPU)
        return dict(
            encoder=self.encoder_total,
            trainable=self.trainable,
            total=self.total,
            step_s=step_s,
            median_s=statistics.median(self.times),
            samples_s=self.batch / step_s,
            steps=len(self.times),
        )


def bench_group(plan: dict[str, dict], env_cfg: EnvConfig, batch: int, rounds: int) -> dict:
    """Round-robin: every round trains each encoder one step, so load drifts hit all alike.

    One untimed warm-up step per encoder (lazy allocation), then ``rounds`` timed rounds.
    """
    trainees = {label: Trainee(fields, env_cfg, batch) for label, fields in plan.items()}
    for t in trainees.values():
        t.step(record=False)
    for r in range(rounds):
        for t in trainees.values():
            t.step()
        print(f"  round {r + 1}/{rounds} done", flush=True)
    return {label: t.result() for label, t in trainees.items()}


def bench_render(task: str, camera: str, size: int, frames: int, out: Path) -> None:
    """Median lit-RGB render time, default visuals vs ``fast_rgb``, on one MetaWorld scene."""
    from lift3d_rl.envs import make_metaworld_env
    from lift3d_rl.envs.transforms import MujocoDepthRender

    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for fast in (False, True):
        env = make_metaworld_env(
            task, camera=camera, image_size=size, render_rgb=True, fast_rgb=fast, seed=0
        )
        env.reset(seed=0)
        render = next(t for t in env.transform if isinstance(t, MujocoDepthRender))
        both, depth_only = [], []
        for _ in range(frames):
            t0 = time.perf_counter()
            _, rgb = render.render()
            both.append(time.perf_counter() - t0)
        render.rgb = False
        for _ in range(frames):
            t0 = time.perf_counter()
            render.render()
            depth_only.append(time.perf_counter() - t0)
        render.rgb = True
        import imageio.v3 as iio

        iio.imwrite(out / f"rgb_{'fast' if fast else 'default'}_{camera}_{size}.png", rgb)
        rgb_ms = 1000 * (statistics.median(both) - statistics.median(depth_only))
        results[fast] = (1000 * statistics.median(both), rgb_ms)
        env.close()
    print(f"\nRGB render, {task} / {camera} at {size}x{size}, median of {frames} frames:")
    for fast, (both_ms, rgb_ms) in results.items():
        label = "fast_rgb=true " if fast else "fast_rgb=false"
        print(f"  {label}: RGB + depth {both_ms:7.1f} ms  (RGB alone ~{rgb_ms:6.1f} ms)")
    print(
        f"  speed-up of the RGB+depth frame: {results[False][0] / results[True][0]:.1f}x; "
        f"frames written to {out}/"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--points", type=int, default=1024)
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument("--steps", type=int, default=5, help="timed steps, CPU-sized encoders")
    parser.add_argument("--full", action="store_true", help="also the ViT-B/ResNet-50 sizes")
    parser.add_argument("--full-steps", type=int, default=2, help="timed steps, full sizes")
    parser.add_argument("--only", help="comma-separated labels (see SMALL and FULL)")
    parser.add_argument("--render", action="store_true", help="time default vs fast RGB")
    parser.add_argument("--render-task", default="assembly")
    parser.add_argument("--camera", default="corner")
    parser.add_argument("--out", default="benchmarks/out", help="where --render writes PNGs")
    args = parser.parse_args()

    env_cfg = EnvConfig(num_points=args.points, image_size=args.image_size)
    small, full = dict(SMALL), dict(FULL) if args.full else {}
    if args.only:
        wanted = set(args.only.split(","))
        unknown = wanted - set(SMALL) - set(FULL)
        if unknown:
            raise SystemExit(f"unknown labels {sorted(unknown)}; expected {[*SMALL, *FULL]}")
        small = {k: v for k, v in SMALL.items() if k in wanted}
        full = {k: v for k, v in FULL.items() if k in wanted}
    print(
        f"batch {args.batch}, {args.points} points / {args.image_size}^2 RGB, "
        f"{torch.get_num_threads()} threads, Adam, MSE on the action; samples/s of the fastest step"
    )
    results = {}
    if small:
        results.update(bench_group(small, env_cfg, args.batch, args.steps))
    if full:
        results.update(bench_group(full, env_cfg, args.batch, args.full_steps))
    base = results.get("pointnet", next(iter(results.values())))["samples_s"]
    print(
        f"\n{'encoder':34s} {'encoder params':>14s} {'policy trainable':>16s} "
        f"{'policy total':>12s} {'min s/step':>10s} {'median':>8s} "
        f"{'samples/s':>10s} {'vs pointnet':>11s} {'steps':>5s}"
    )
    for label, r in results.items():
        print(
            f"{label:34s} {r['encoder']:14,d} {r['trainable']:16,d} {r['total']:12,d} "
            f"{r['step_s']:10.3f} {r['median_s']:8.3f} "
            f"{r['samples_s']:10.1f} {r['samples_s'] / base:10.3f}x {r['steps']:5d}"
        )
    if args.render:
        bench_render(args.render_task, args.camera, args.image_size, 10, Path(args.out))


if __name__ == "__main__":
    main()
