"""How much 3D position each lifted-PE construction keeps, side by side.

For each plane option (``position``, ``mirror``, ``official``; models/lifting.py) and plane
count (1/2/4/6; ``official``: 6), on a fixed 2D sin-cos grid and on a random grid (7 x 7,
768 channels, as CLIP B/32 has), prints:

* ``recover``: nearest-neighbour retrieval accuracy of ``--centres`` random centres in the
  normalised workspace box from their PEs alone (matched against a ``--lattice``^3
  reference lattice; recovered = within one lattice step on every axis), and the mean
  error of the retrieved centre (normalised units, the box is 2 wide);
* ``mirror x/y/z``: the mean PE distance between a centre and its mirror image along that
  axis, divided by the median distance between two unrelated centres (0 = blind).

Usage::

    python benchmarks/bench_lifting.py
    python benchmarks/bench_lifting.py --channels 256 --centres 500
"""

from __future__ import annotations

import argparse

from lift3d_rl.models.lifting import LIFTINGS, MultiPlaneLifting, plane_names
from lift3d_rl.models.lifting_probe import (
    mirror_ratios,
    random_grid,
    recovery_accuracy,
    sincos_grid,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--channels", type=int, default=768)
    parser.add_argument("--grid", type=int, default=7)
    parser.add_argument("--centres", type=int, default=1000)
    parser.add_argument("--lattice", type=int, default=17)
    args = parser.parse_args()
    grids = {
        "sin-cos": sincos_grid(args.grid, args.channels),
        "random": random_grid(args.grid, args.channels),
    }
    head = f"{'option':<9} {'planes':>6}"
    for name in grids:
        head += f" | {name + ' recover':>15} {'err':>5} {'mirror x':>8} {'y':>5} {'z':>5}"
    print(head)
    print("-" * len(head))
    for option in LIFTINGS:
        for planes in (1, 2, 4, 6):
            try:
                plane_names(option, planes)
            except ValueError:
                continue
            lifting = MultiPlaneLifting(planes, option)
            row = f"{option:<9} {planes:>6}"
            for grid in grids.values():
                rec = recovery_accuracy(lifting, grid, n=args.centres, lattice=args.lattice)
                mx, my, mz = mirror_ratios(lifting, grid, n=args.centres)
                row += (f" | {rec.accuracy:>15.3f} {rec.mean_error:>5.3f}"
                        f" {mx:>8.2f} {my:>5.2f} {mz:>5.2f}")
            print(row, flush=True)


if __name__ == "__main__":
    main()
