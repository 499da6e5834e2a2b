"""The layering contract, read from the code's own imports (grimp's import graph).

Layers from the ground floor up (README "What is in the box"): a module may import its own
layer and the ones below, never one above, and no set of modules may import each other in
a loop. Function-level imports count too: a lazy import does not make an upward
dependency go away. A new module must be given a layer here (the test names it).
"""

from __future__ import annotations

import sys
from pathlib import Path

import grimp
import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

# (layer, module prefixes), ground floor first. A module belongs to the layer of its
# longest matching prefix; a prefix "a.b" matches "a.b" and "a.b.*".
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("foundation", (
        "lift3d_rl", "lift3d_rl.keys", "lift3d_rl.config", "lift3d_rl.atomic", "lift3d_rl.disk",
        "lift3d_rl.threads", "lift3d_rl.geometry", "lift3d_rl.metrics", "lift3d_rl.console",
        "lift3d_rl.checks", "lift3d_rl.weights", "lift3d_rl.viz", "lift3d_rl.launchers",
        "lift3d_rl.testing",
    )),
    ("envs", ("lift3d_rl.envs",)),
    ("data", ("lift3d_rl.data",)),
    ("models", ("lift3d_rl.models",)),
    ("training", ("lift3d_rl.training",)),
    ("reporting", ("lift3d_rl.reporting",)),
    # a trained policy out: load a run and act (deploy), serve it to a robot process (serve)
    ("deploy", ("lift3d_rl.deploy", "lift3d_rl.serve")),
    # aliases of moved modules, kept for one release: they import their new homes
    ("compat", ("lift3d_rl.validate", "lift3d_rl.multitask", "lift3d_rl.results",
                "lift3d_rl.catalog")),
)

# Inside a package: the same rule between its own floors (package facades excluded).
SUBLAYERS: dict[str, tuple[tuple[str, ...], ...]] = {
    "lift3d_rl.envs": (
        ("registry", "gl", "cameras", "info", "transforms"),
        ("benchmark",),
        ("instructions",),
        ("stack",),
        ("suite",),
        ("task_list", "metaworld", "adroit", "perturb"),
        ("checks",),
    ),
    "lift3d_rl.data": (
        ("signature", "expert", "sequences", "calibration_checks", "calibration",
         "actions"),
        ("storage", "storage_stream"),
        ("real_episodes", "real_clouds"),  # recorded episodes, their checks and clouds
        ("real_diagnose",),  # why a frame gave no point
        ("real_import", "real_cli", "real_dataset"),  # write, command line, read back
        ("frames", "episodes", "checks", "replay", "view", "real", "minari_replay"),
        ("collect", "minari", "frames_sim", "frames_lerobot",  # the sources
         "import_lerobot", "import_zarr", "export_lerobot"),
        ("demos", "frame_sources"),  # the dispatchers above them
    ),
    "lift3d_rl.reporting": (
        ("runs", "robustness", "catalog"),
        ("cells",),  # a cell's mean or what it misses
        ("layout",),  # the Tables: columns, Markdown, CSV
        ("curves",),
        ("tables",),  # build_tables, write_outputs
    ),
}


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    sys.path.insert(0, str(SRC))
    try:
        return grimp.build_graph("lift3d_rl", cache_dir=None)
    finally:
        sys.path.remove(str(SRC))


def _layer(module: str) -> int | None:
    best: tuple[int, int] | None = None  # (prefix length, layer index)
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and (best is None or len(p) > best[0]):
                best = (len(p), i)
    return None if best is None else best[1]


def _imports(graph: grimp.ImportGraph) -> list[tuple[str, str]]:
    return sorted((m, d) for m in graph.modules for d in graph.find_modules_directly_imported_by(m))


def _where(graph: grimp.ImportGraph, importer: str, imported: str) -> str:
    details = graph.get_import_details(importer=importer, imported=imported)
    return ", ".join(f"line {d['line_number']}" for d in details) or "?"


def test_every_module_has_a_layer(graph):
    missing = sorted(m for m in graph.modules if _layer(m) is None)
    assert not missing, f"give these modules a layer in tests/test_architecture.py: {missing}"


def test_no_lower_layer_imports_a_higher_one(graph):
    names = [name for name, _ in LAYERS]
    upward = [
        f"{a} ({names[_layer(a)]}) imports {b} ({names[_layer(b)]}) at {_where(graph, a, b)}"
        for a, b in _imports(graph)
        if _layer(a) is not None and _layer(b) is not None and _layer(a) < _layer(b)
    ]
    assert not upward, "imports from a lower layer up:\n  " + "\n  ".join(upward)


@pytest.mark.parametrize("package", sorted(SUBLAYERS))
def test_no_upward_import_inside_a_package(graph, package):
    floors = {f"{package}.{name}": i
              for i, names in enumerate(SUBLAYERS[package]) for name in names}

    def floor(module: str) -> int | None:
        for name, i in floors.items():
            if module == name or module.startswith(name + "."):
                return i
        return None

    children = sorted(m for m in graph.modules if m.startswith(package + ".")
                      and m.count(".") == package.count(".") + 1)
    unplaced = [m for m in children if floor(m) is None]
    assert not unplaced, f"give these modules a floor of {package} in SUBLAYERS: {unplaced}"
    upward = [f"{a} imports {b} at {_where(graph, a, b)}" for a, b in _imports(graph)
              if floor(a) is not None and floor(b) is not None and floor(a) < floor(b)]
    assert not upward, f"upward imports inside {package}:\n  " + "\n  ".join(upward)


def _cycles(edges: list[tuple[str, str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    adj: dict[str, list[str]] = {}
    for a, b in edges:
        adj.setdefault(a, []).append(b)
        adj.setdefault(b, [])
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for root in adj:
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = len(index)
                stack.append(v)
                on_stack.add(v)
            for j in range(i, len(adj[v])):
                w = adj[v][j]
                if w not in index:
                    work += [(v, j + 1), (w, 0)]
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[v])
    return out


def test_cycle_finder_finds_a_loop():
    assert _cycles([("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")]) == [["a", "b", "c"]]
    assert _cycles([("a", "b"), ("b", "c")]) == []


def test_no_import_loops(graph):
    loops = _cycles(_imports(graph))
    assert not loops, "import loops (each line: modules that import each other):\n  " + \
        "\n  ".join(" <-> ".join(c) for c in loops)
