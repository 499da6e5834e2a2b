"""Print the numbers of the package's shape, read from the code: the import graph with string
imports included (modules, arrows between layers, arrows that run back up, loops), deploy/serve
-> training arrows, modules over 450 lines, functions over 60 lines, README lines.

    python scripts/architecture_report.py            # this checkout
    python scripts/architecture_report.py --json     # the same as one JSON object

The layers are tests/test_architecture.py's LAYERS (the contract the suite enforces). A string
import is a string constant of the form ``lift3d_rl.<module>[:<name>]`` outside a docstring
(the registries load suites and encoders that way): it counts as an arrow from the module that
imports the named one at run time with ``importlib.import_module`` (the holder itself, or the
loader that reads the holder's table).
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from pathlib import Path

import grimp

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"
LONG_MODULE, LONG_FUNCTION = 450, 60


def report() -> dict:
    sys.path.insert(0, str(SRC))
    sys.path.insert(0, str(REPO / "tests"))
    import test_architecture as contract

    graph = grimp.build_graph("lift3d_rl", cache_dir=None)
    modules = set(graph.modules)
    static = sorted((a, b) for a in modules for b in graph.find_modules_directly_imported_by(a))
    strings = contract.string_imports(graph)  # the suite's own reader
    edges = sorted(set(static) | set(strings))
    names = [n for n, _ in contract.LAYERS]
    layer = {m: contract._layer(m) for m in modules}
    between = [(a, b) for a, b in edges if layer[a] is not None and layer[b] is not None
               and layer[a] != layer[b]]
    up = [(a, b) for a, b in between if layer[a] < layer[b]]
    unplaced = sorted(m for m in modules if layer[m] is None)
    dep_train = [(a, b) for a, b in edges if a.split(".")[1] in {"deploy", "serve"}
                 and b.split(".")[1] == "training"]
    long_modules, long_functions = [], []
    for path in sorted(SRC.rglob("*.py")):
        text = path.read_text()
        n = len(text.splitlines())
        rel = str(path.relative_to(SRC))
        if n > LONG_MODULE:
            long_modules.append((rel, n))
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = node.end_lineno - node.lineno + 1
                if length > LONG_FUNCTION:
                    long_functions.append((f"{rel}::{node.name}", length))
    readme = REPO / "README.md"
    return {
        "modules": len(modules),
        "arrows": len(edges),
        "string_arrows": len(strings),
        "arrows_between_layers": len(between),
        "arrows_up": [f"{a} -> {b}" for a, b in up],
        "loops": [" <-> ".join(c) for c in contract._cycles(edges)],
        "layers": names,
        "modules_without_a_layer": unplaced,
        "deploy_or_serve_to_training": [f"{a} -> {b}" for a, b in dep_train],
        f"modules_over_{LONG_MODULE}_lines": sorted(long_modules, key=lambda x: -x[1]),
        f"functions_over_{LONG_FUNCTION}_lines": sorted(long_functions, key=lambda x: -x[1]),
        "readme_lines": len(readme.read_text().splitlines()) if readme.exists() else 0,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    r = report()
    if args.json:
        print(json.dumps(r, indent=1))
        return 0
    for key, value in r.items():
        if isinstance(value, list):
            print(f"{key}: {len(value)}")
            for item in value[:40]:
                print(f"    {item}")
        else:
            print(f"{key}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
