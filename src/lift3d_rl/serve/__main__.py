"""``lift3d-serve RUN [--host H] [--port P] ...`` (or ``python -m lift3d_rl.serve``): serve a
run's policy (the command-line convention is :mod:`lift3d_rl.console`'s)."""

from __future__ import annotations

import argparse
import logging
import os
from collections.abc import Sequence

from lift3d_rl import console
from lift3d_rl.cameras import CalibrationError
from lift3d_rl.deploy import CalibrationMismatchError, load_policy
from lift3d_rl.serve.client import API_KEY_ENV
from lift3d_rl.serve.server import PolicyServer, message_limit
from lift3d_rl.weights import CheckpointCorruptedError, CheckpointMismatchError

# What load_policy raises for a run that cannot be served as given (not a bug); a
# --calibration file that cannot be read as a camera is the cameras' CalibrationError.
LOAD_ERRORS = (FileNotFoundError, CheckpointCorruptedError, CheckpointMismatchError,
               CalibrationError, CalibrationMismatchError)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The server's options; argparse exits with status 2 on any that cannot be right."""
    p = console.command_parser(
        "lift3d-serve", "lift3d_rl.serve",
        "Serve a trained lift3d_rl policy over websockets (msgpack + numpy; our "
        "PolicyClient and openpi's WebsocketClientPolicy both connect).")
    p.add_argument("run", help="a run directory (its checkpoints/best.pt) or a .pt checkpoint")
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (default 127.0.0.1, this machine only; "
                        "0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (0: any free port)")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:1, ...")
    p.add_argument("--calibration", default=None,
                   help="JSON/YAML camera calibration used when a request sends none (clients "
                        "send calibrations as values, never as file names)")
    p.add_argument("--accept-calibration", action="store_true",
                   help="run with calibrations that differ from the run's camera")
    p.add_argument("--seed", type=int, default=None, help="diffusion policies' sampling seed")
    p.add_argument("--torch-threads", type=int, default=None, help="intra-op threads per act")
    p.add_argument("--api-key", default=None,
                   help="require the header 'Authorization: Api-Key <key>' (default: the "
                        f"{API_KEY_ENV} environment variable, if set; prefer it: a command "
                        "line is visible to every user of the machine)")
    p.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN",
                   help="accept connections from web pages of this origin (e.g. "
                        "http://localhost:3000; repeatable); any other Origin is refused")
    p.add_argument("--max-batch", type=int, default=8,
                   help="robots per request that the message size bound allows (default 8)")
    p.add_argument("--max-message-mb", type=float, default=None,
                   help="the largest message taken, in MiB (default: the run's largest "
                        "observation times --max-batch)")
    args = p.parse_args(argv)
    if args.api_key is None:
        args.api_key = os.environ.get(API_KEY_ENV) or None
    if args.max_batch < 1:
        p.error(f"--max-batch must be at least 1; got {args.max_batch}")
    if args.max_message_mb is not None and not args.max_message_mb > 0:
        p.error(f"--max-message-mb must be positive; got {args.max_message_mb}")
    if args.api_key is not None and not args.api_key.strip():
        p.error(f"--api-key (or {API_KEY_ENV}) is empty: give a key, or leave both unset")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """Load the run's policy and serve it until interrupted (Ctrl-C: status 0)."""
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="[lift3d_rl.serve] %(message)s")
    try:
        policy = load_policy(args.run, device=args.device, calibration=args.calibration,
                             accept_calibration=args.accept_calibration, seed=args.seed,
                             torch_threads=args.torch_threads)
    except LOAD_ERRORS as err:  # the run cannot be served as given: say why, no traceback
        return console.fail(err)
    limit = (message_limit(policy.metadata(), args.max_batch) if args.max_message_mb is None
             else int(args.max_message_mb * 2**20))
    server = PolicyServer(policy, args.host, args.port, api_key=args.api_key,
                          allow_origins=args.allow_origin, max_batch=args.max_batch,
                          max_message_bytes=limit)
    key = "an API key" if args.api_key else "no API key"
    console.emit(f"[lift3d_rl.serve] {policy.checkpoint} on {policy.device}: serving on "
                 f"{server.url} ({key}, messages up to {limit / 2**20:.1f} MiB)")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.shutdown()
    return console.OK


if __name__ == "__main__":
    raise SystemExit(main())
