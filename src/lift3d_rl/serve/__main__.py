"""``python -m lift3d_rl.serve RUN [--host H] [--port P] ...``: serve a run's policy."""

from __future__ import annotations

import argparse
import logging
import sys

from lift3d_rl.deploy import load_policy
from lift3d_rl.serve.server import PolicyServer


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m lift3d_rl.serve",
        description="Serve a trained lift3d_rl policy over websockets (msgpack + numpy).")
    p.add_argument("run", help="a run directory (its checkpoints/best.pt) or a .pt checkpoint")
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (default 127.0.0.1, this machine only; "
                        "0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (0: any free port)")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, ...")
    p.add_argument("--calibration", default=None,
                   help="JSON/YAML camera calibration used when a request sends none")
    p.add_argument("--accept-calibration", action="store_true",
                   help="run with calibrations that differ from the run's camera")
    p.add_argument("--seed", type=int, default=None, help="diffusion policies' sampling seed")
    p.add_argument("--torch-threads", type=int, default=None, help="intra-op threads per act")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[lift3d_rl.serve] %(message)s")
    policy = load_policy(args.run, device=args.device, calibration=args.calibration,
                         accept_calibration=args.accept_calibration, seed=args.seed,
                         torch_threads=args.torch_threads)
    server = PolicyServer(policy, args.host, args.port)
    print(f"[lift3d_rl.serve] {policy.checkpoint} on {policy.device}: serving on {server.url}",
          flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
