"""``act`` latency on CPU: in-process ``DeployedPolicy.act`` vs through the policy server.

    python benchmarks/bench_deploy.py                      # quickstart, PointNet, ViT-B/32 Lift3D
    python benchmarks/bench_deploy.py --calls 40 --models quickstart,pointnet

For each model (random weights, written to a temporary run directory): the quickstart
preset (tiny lifted ViT, 128 px, 512 points), the PointNet baseline on the quickstart env,
and the paper's ViT-B/32 Lift3D shape (CLIP ViT-B/32 + LoRA, 224 px, 1024 points,
``pretrained=false``). Frames are rendered first (MetaWorld ``button-press``, camera
``corner``, along a short rollout), so only ``act`` is timed: back-projection, crop, FPS
and the forward pass, plus, through the server, msgpack encoding and the websocket round
trip on loopback to a ``python -m lift3d_rl.serve`` process. The two paths alternate in
rounds (the machine is shared) and both use one torch thread. Prints p50 / p99 per path
and their ratio, side by side, and the server's own compute time.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from lift3d_rl.deploy import load_policy  # before torchrl.envs: picks MuJoCo's GL back-end

ROOT = Path(__file__).resolve().parents[1]
MODELS = {
    "quickstart": ("quickstart", []),
    "pointnet": ("quickstart", ["+method=pointnet"]),
    "vit_b32_lift3d": ("paper", ["policy.encoder.pretrained=false"]),
}


def compose(name: str, overrides: list[str]):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from lift3d_rl.config import register_configs
    from lift3d_rl.training.run import as_bc_config

    register_configs()
    with initialize_config_dir(str(ROOT / "recipes" / "conf"), version_base="1.3"):
        return as_bc_config(hydra_compose(name, overrides=overrides))


def write_run(model: str, root: Path) -> Path:
    from lift3d_rl.runs.checkpoint import save_checkpoint
    from lift3d_rl.runs.policy import make_policy_default

    cfg = compose(*MODELS[model])
    torch.manual_seed(0)
    policy = make_policy_default(cfg)
    run = root / model
    save_checkpoint(run / "checkpoints" / "best.pt", model=policy, scheduler=None,
                    optimizer=torch.optim.Adam(policy.parameters()),
                    config=dataclasses.asdict(cfg), counters={"epoch": 0, "step": 0})
    return run


def frames(policy, n: int) -> list[dict]:
    from lift3d_rl.envs import make_env

    env = make_env(dataclasses.replace(policy.env_cfg, keep_depth=True), seed=0)
    out = []
    try:
        td = env.reset()
        for _ in range(n):
            out.append({"depth": td["depth"].numpy().copy(),
                        "robot_state": td["robot_state"].numpy().copy()})
            td["action"] = torch.rand(4) * 2 - 1
            td = env.step(td)["next"]
    finally:
        env.close()
    return out


def start_server(run: Path) -> tuple[subprocess.Popen, str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"),
                                                        os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-m", "lift3d_rl.serve", str(run), "--port", "0",
                             "--torch-threads", "1"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        match = re.search(r"serving on (ws://\S+)", line)
        if match:
            return proc, match.group(1)
    proc.kill()
    raise RuntimeError("the server did not start")


def pct(ms: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(ms), q))


def bench(model: str, root: Path, calls: int, rounds: int) -> dict:
    from lift3d_rl.serve.client import PolicyClient

    run = write_run(model, root)
    policy = load_policy(run, torch_threads=1)
    obs = frames(policy, 8)
    proc, url = start_server(run)
    local, remote, server_ms = [], [], []
    try:
        client = PolicyClient(url, timeout=600)
        for o in obs[:2]:  # warm-up (first-call allocations, caches)
            policy.act(o)
            client.act(o)
        per = max(1, calls // rounds)
        for r in range(rounds):
            for i in range(per):
                o = obs[(r * per + i) % len(obs)]
                t0 = time.perf_counter()
                policy.act(o)
                local.append((time.perf_counter() - t0) * 1e3)
            for i in range(per):
                o = obs[(r * per + i) % len(obs)]
                t0 = time.perf_counter()
                reply = client.act(o)
                remote.append((time.perf_counter() - t0) * 1e3)
                server_ms.append(reply["server_ms"])
        client.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    cfg = policy.config
    enc = cfg.policy.encoder
    return {"model": model, "encoder": enc.name + (f"/{enc.backbone}" if enc.name == "lift3d"
                                                   else ""),
            "image": policy.env_cfg.image_size, "points": policy.env_cfg.num_points,
            "n": len(local), "local": local, "remote": remote, "server": server_ms}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default=",".join(MODELS))
    ap.add_argument("--calls", type=int, default=60, help="act calls per path and model")
    ap.add_argument("--rounds", type=int, default=6, help="alternations of the two paths")
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for model in args.models.split(","):
            rows.append(bench(model, Path(tmp), args.calls, args.rounds))
            r = rows[-1]
            print(f"  measured {model}: {r['n']} calls per path", flush=True)
    print(f"\nact latency, CPU, 1 torch thread (ms; {rows[0]['n']} calls per path, "
          "alternating rounds)")
    head = (f"{'model':<16}{'encoder':<28}{'img':>5}{'pts':>6}  {'in-proc p50':>11}"
            f"{'p99':>8}  {'server p50':>10}{'p99':>8}  {'compute p50':>11}  "
            f"{'transport p50':>13}  {'ratio p50':>9}{'p99':>6}")
    print(head)
    print("-" * len(head))
    for r in rows:
        lp50, lp99 = pct(r["local"], 50), pct(r["local"], 99)
        rp50, rp99 = pct(r["remote"], 50), pct(r["remote"], 99)
        print(f"{r['model']:<16}{r['encoder']:<28}{r['image']:>5}{r['points']:>6}  "
              f"{lp50:>11.1f}{lp99:>8.1f}  {rp50:>10.1f}{rp99:>8.1f}  "
              f"{pct(r['server'], 50):>11.1f}  "
              f"{np.median(np.subtract(r['remote'], r['server'])):>13.1f}  "
              f"{rp50 / lp50:>9.2f}{rp99 / lp99:>6.2f}")
    print("compute: act inside the server; transport: round trip minus compute (msgpack + "
          "websocket on loopback); ratio: server / in-process")


if __name__ == "__main__":
    main()
