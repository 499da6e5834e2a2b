"""Summarise training runs into the paper's tables.

Usage::

    python recipes/summarize.py runs/sweep_baselines [more dirs or 'globs/*'] \\
        [--out results] [--method-key auto|exp_name|policy.encoder.name,...] \\
        [--tasks metaworld,adroit|button-press,adroit/door] [--cameras corner,corner2] \\
        [--seeds 0,1,2] [--no-plot] [--no-paper] [--all-groups]

Prints the Markdown tables (MetaWorld Easy (7) / Medium (5) / Hard (2) / Very hard (1)
group means and Mean S.R., next to Adroit's hammer / door / pen and their mean when Adroit
runs are there: the paper's Table 4; then per-task success, Adroit first: Table 6; best
and last success) and writes ``results.md``, ``results.csv`` and ``success_curves.png``
under ``--out`` (default: ``results/`` inside the first runs argument, so nothing lands in
the current directory unasked). A cell that lacks any expected run (task x camera x seed)
says which instead of averaging over the rest. A suite name in ``--tasks`` asks for its
paper tasks (``metaworld``: the 15, ``adroit``: hammer, door, pen), so absent tasks show
as n/a; Adroit tasks are named ``adroit/<task>``. Groups that no method has a complete
cell for (a one-task run's) are left out unless ``--all-groups`` or a suite name in
``--tasks`` asks for them.
MetaWorld methods with a row in the paper (``envs/metaworld.yaml``: ``paper``; the method
presets ``pointnet``, ``pointnet2``, ``dp3``, ``clip``, ``r3m``, ``vc1``, ...) also get a table
of our best success next to the paper's Table 6 number per task and group
(``--no-paper``: skip it).

``--robustness``: instead, the perturbed-evaluation table (success on the original scene
and under each ``eval.perturb`` factor, with absolute and relative drops, per method and
task) from the ``recipes/eval_metaworld.py`` JSONs under the paths, written to
``robustness.md``, ``robustness.csv`` and ``robustness.png`` (under ``--out``, with the same
default).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lift3d_rl.atomic import write_text_atomic
from lift3d_rl.envs.benchmark import BENCHMARKS
from lift3d_rl.reporting import build_tables, load_runs, suite_tasks, write_outputs


def _csv(text: str | None) -> list[str] | None:
    return [t for t in text.split(",") if t] if text else None


def _default_out(first: str) -> Path:
    """``<first runs argument>/results`` (its folder before any glob character)."""
    import re

    base = Path(re.split(r"[*?\[]", first, maxsplit=1)[0] or ".")
    return (base if base.is_dir() else base.parent) / "results"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="run directories, parents of runs, or globs")
    parser.add_argument("--out", help="output directory (default: results/ under the first "
                                      "runs argument, not the current directory)")
    parser.add_argument(
        "--method-key",
        default="auto",
        help="how to name methods: auto (encoder + ablation fields), exp_name "
        "(logger.exp_name) or comma-separated config paths",
    )
    parser.add_argument(
        "--tasks",
        help="comma-separated tasks and suites ('metaworld': the paper's 15, 'adroit': "
        "adroit/hammer, adroit/door, adroit/pen)",
    )
    parser.add_argument("--cameras", help="expected cameras (default: every camera seen)")
    parser.add_argument("--seeds", help="expected seeds (default: every seed seen)")
    parser.add_argument("--no-plot", action="store_true", help="skip success_curves.png")
    parser.add_argument("--no-paper", action="store_true",
                        help="leave out the paper's numbers (Table 6)")
    parser.add_argument("--all-groups", action="store_true",
                        help="show every group of the suites, also those without data (n/a)")
    parser.add_argument("--robustness", action="store_true",
                        help="the perturbed-evaluation table instead: success per method, task "
                        "and eval.perturb factor from eval_metaworld.py JSONs under the paths")
    args = parser.parse_args(argv)
    if args.robustness:
        return _robustness(args)

    tasks = _csv(args.tasks)
    all_groups = args.all_groups or any(t in BENCHMARKS for t in tasks or [])
    if tasks:
        tasks = [t for item in tasks for t in (suite_tasks(item) if item in BENCHMARKS else [item])]
    seeds = [int(s) for s in _csv(args.seeds)] if args.seeds else None
    runs = load_runs(args.runs, method_key=args.method_key)
    tables = build_tables(runs, tasks=tasks, cameras=_csv(args.cameras), seeds=seeds,
                          paper={} if args.no_paper else None, all_groups=all_groups)
    print(tables.markdown())
    out = args.out or _default_out(args.runs[0])
    for path in write_outputs(tables, out, plot=not args.no_plot):
        print(f"wrote {path}")
    return 0


def _robustness(args: argparse.Namespace) -> int:
    from lift3d_rl.reporting.robustness import load_evaluations, robustness_table

    table = robustness_table(load_evaluations(args.runs))
    print(table.markdown())
    out = Path(args.out) if args.out else _default_out(args.runs[0])
    paths = [write_text_atomic(table.markdown() + "\n", out / "robustness.md"),
             table.write_csv(out / "robustness.csv")]
    if not args.no_plot:
        paths.append(table.plot(out / "robustness.png"))
    for path in paths:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
