"""The layering contract, read from the code's own imports (grimp's import graph).

Layers from the ground floor up (docs/architecture.md "### The layers", checked against LAYERS
below): a module may import its own layer and the ones below, never one above, and no set of
modules may import each other in a loop. Function-level imports count too: a lazy import does not
make an upward dependency go away. A new module must be given a layer here (the test names
it), and a new module of a package with floors (SUBLAYERS) a floor.
"""

from __future__ import annotations

import ast
import re
import sys
from collections.abc import Iterable
from pathlib import Path

import grimp
import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"

# (layer, module names), ground floor first. A module belongs to the layer of its longest
# matching name; a name "a.b" matches "a.b" and "a.b.*", except the root package
# "lift3d_rl", which matches itself only: there is no catch-all, so a new module must be
# listed here (test_every_module_has_a_layer names it).
ROOT = "lift3d_rl"
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("foundation", (
        ROOT, "lift3d_rl.keys", "lift3d_rl.config", "lift3d_rl.atomic", "lift3d_rl.disk",
        "lift3d_rl.threads", "lift3d_rl.geometry", "lift3d_rl.fps_triton", "lift3d_rl.metrics",
        "lift3d_rl.console", "lift3d_rl.checks", "lift3d_rl.weights", "lift3d_rl.viz",
        "lift3d_rl.launchers", "lift3d_rl.testing",
    )),
    # the one camera model: pinhole rays, conventions, calibrations, rigs, their files
    ("cameras", ("lift3d_rl.cameras",)),
    ("envs", ("lift3d_rl.envs",)),
    ("data", ("lift3d_rl.data",)),
    ("models", ("lift3d_rl.models",)),
    # a run on disk -> its config and its module: what training writes and the rest reads
    ("runs", ("lift3d_rl.runs",)),
    ("training", ("lift3d_rl.training",)),
    ("reporting", ("lift3d_rl.reporting",)),
    # a trained policy out: load a run and act (deploy), serve it to a robot process (serve)
    ("deploy", ("lift3d_rl.deploy", "lift3d_rl.serve")),
)

# Inside a package: the same rule between its own floors, which name modules of its
# subpackages too ("recordings.cli"); package facades (``__init__``) are excluded.
SUBLAYERS: dict[str, tuple[tuple[str, ...], ...]] = {
    "lift3d_rl.cameras": (
        ("conventions", "pinhole", "checks", "io"),
        ("fields",),  # the one parser of a camera's mapping
        ("calibration",),  # one camera
        ("rig",),  # several
    ),
    "lift3d_rl.config": (
        ("env", "policy", "evaluation"),  # the sections
        ("data",),  # data, and the collect recipe's schema (an env + data)
        ("train",),  # what every training run shares; BCConfig
        ("offline", "checkpoint_eval", "stage1", "upgrade"),  # the other recipes; old saves
        ("store",),  # the one hydra registration, over every recipe's schema
    ),
    "lift3d_rl.envs": (
        ("registry", "gl", "cameras", "info", "transforms"),
        ("benchmark",),
        ("instructions", "suite_base"),  # suite_base: what a suite's module imports
        ("stack",),
        ("suite",),
        ("task_list", "metaworld", "adroit", "perturb"),
        ("checks", "builders"),  # builders: make_metaworld_env, make_adroit_env
    ),
    "lift3d_rl.data": (
        ("signature", "demos.expert", "sequences", "recordings.actions"),
        ("storage", "storage_guard", "storage_stream"),
        # recorded episodes, their checks and clouds; how LeRobot stores depth, its media files
        ("recordings.episodes", "recordings.clouds", "lerobot.depth", "lerobot.media"),
        ("recordings.diagnose",),  # why a frame gave no point
        # write, command line, read back; the LeRobot format read (one reader for all uses)
        ("recordings.importer", "recordings.cli", "recordings.dataset", "lerobot.reader"),
        ("frames.store", "episodes", "checks", "replay", "view", "demos.minari_replay"),
        ("demos.collect", "demos.minari", "frames.sim", "frames.lerobot",  # the sources
         "lerobot.recordings", "recordings.dp3_zarr", "lerobot.writer"),
        ("demos.sources", "frames.sources"),  # the dispatchers above them
    ),
    "lift3d_rl.models": (
        ("heads", "hub", "lifting", "lora", "losses", "tokenizer", "unet1d"),
        ("diffusion", "official"),  # the DP head; the official Lift3D's weights
        ("backbones", "check_official"),
        ("encoders", "mae"),
        ("conditioning", "lifting_probe", "token_cache"),
        ("policy",),
        ("checks",),  # the policy section of a config, over every registry
    ),
    "lift3d_rl.runs": (
        ("checkpoint", "config", "device", "rundir"),
        ("policy",),  # built from a config, its weights from a checkpoint
    ),
    "lift3d_rl.training": (
        ("augment", "device", "distributed", "eval_envs", "eval_output", "eval_workers",
         "logger", "mae_grid", "plots"),
        ("claim", "evaluate", "objective", "optim", "sampler"),
        ("checks", "resume_checks", "video"),
        ("loop", "multitask"),
        ("mae", "task_balance"),
        ("bc",),
        ("offline", "run"),  # the two trainers
        ("evaluate_checkpoint", "recipe"),  # what the recipes call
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


def _matches(module: str, name: str) -> bool:
    return module == name or (name != ROOT and module.startswith(name + "."))


def _layer(module: str) -> int | None:
    """The index in LAYERS of ``module``'s layer, or None where no entry names it."""
    best: tuple[int, int] | None = None  # (name length, layer index)
    for i, (_, names) in enumerate(LAYERS):
        for p in names:
            if _matches(module, p) and (best is None or len(p) > best[0]):
                best = (len(p), i)
    return None if best is None else best[1]


def _floor(package: str, module: str) -> int | None:
    """The index in SUBLAYERS[package] of ``module``'s floor, or None where none names it."""
    for i, names in enumerate(SUBLAYERS[package]):
        for name in names:
            if _matches(module, f"{package}.{name}"):
                return i
    return None


def _is_package(module: str) -> bool:
    return (SRC / module.replace(".", "/")).is_dir()


def _unplaced(modules: Iterable[str]) -> list[str]:
    return sorted(m for m in modules if _layer(m) is None)


def _imports(graph: grimp.ImportGraph) -> list[tuple[str, str]]:
    return sorted((m, d) for m in graph.modules for d in graph.find_modules_directly_imported_by(m))


MODULE_STRING = re.compile(r"^(lift3d_rl(?:\.\w+)+)(?::\w+)?$")


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC).with_suffix("")
    return ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)


def _docstrings(tree: ast.AST) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def string_imports(graph: grimp.ImportGraph) -> list[tuple[str, str]]:
    """(importer, module) for every string constant under src/ that names a module
    (``"lift3d_rl.envs.metaworld:MetaWorldSuite"``), which grimp does not see.

    The importer is the module that holds the string if it calls ``importlib.import_module``
    itself, else each module that imports the holder and calls it (a registry's table of
    names, read by its loader: the loader imports the named module at run time, the table's
    module does not). Docstrings are not code.
    """
    modules = set(graph.modules)
    named: dict[str, set[str]] = {}
    loaders = set()
    for path in sorted(SRC.rglob("*.py")):
        mod, text = _module_name(path), path.read_text()
        if "import_module(" in text:
            loaders.add(mod)
        tree = ast.parse(text)
        skip = _docstrings(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                    and id(node) not in skip:
                m = MODULE_STRING.match(node.value)
                if m and m.group(1) in modules and m.group(1) != mod:
                    named.setdefault(mod, set()).add(m.group(1))
    edges = set()
    for holder, targets in named.items():
        importers = {holder} if holder in loaders else {
            m for m in loaders if holder in graph.find_modules_directly_imported_by(m)}
        edges |= {(i, t) for i in importers for t in targets if i != t}
    return sorted(edges)


def test_string_imports_are_read(graph):
    # the suite registry's table (envs.registry) is imported by its loader (envs.suite)
    edges = string_imports(graph)
    assert ("lift3d_rl.envs.suite", "lift3d_rl.envs.metaworld") in edges
    assert not any(a == "lift3d_rl.envs.registry" for a, _ in edges)


def _where(graph: grimp.ImportGraph, importer: str, imported: str) -> str:
    details = graph.get_import_details(importer=importer, imported=imported)
    return ", ".join(f"line {d['line_number']}" for d in details) or "?"


def test_a_new_module_has_no_layer_until_listed():
    # what test_every_module_has_a_layer reports for a module nobody listed
    assert _layer("lift3d_rl.zz_new") is None
    assert _unplaced(["lift3d_rl", "lift3d_rl.keys", "lift3d_rl.zz_new"]) == ["lift3d_rl.zz_new"]
    assert _layer("lift3d_rl") == 0 and _layer("lift3d_rl.keys") == 0
    assert _layer("lift3d_rl.envs.zz_new") == [n for n, _ in LAYERS].index("envs")
    assert _layer("lift3d_rl.serve.zz_new") == [n for n, _ in LAYERS].index("deploy")
    assert _layer("lift3d_rl.runs.zz_new") == [n for n, _ in LAYERS].index("runs")
    for package in SUBLAYERS:
        assert _floor(package, f"{package}.zz_new") is None


def test_every_module_has_a_layer(graph):
    missing = _unplaced(graph.modules)
    assert not missing, f"give these modules a layer in tests/test_architecture.py: {missing}"


def test_no_lower_layer_imports_a_higher_one(graph):
    names = [name for name, _ in LAYERS]
    upward = [
        f"{a} ({names[_layer(a)]}) imports {b} ({names[_layer(b)]}) at {_where(graph, a, b)}"
        for a, b in sorted(set(_imports(graph)) | set(string_imports(graph)))
        if _layer(a) is not None and _layer(b) is not None and _layer(a) < _layer(b)
    ]
    assert not upward, "imports from a lower layer up:\n  " + "\n  ".join(upward)


def _reached(edges: Iterable[tuple[str, str]], start: Iterable[str]) -> set[str]:
    """Every module imported, directly or through others, by a module of ``start``."""
    adj: dict[str, list[str]] = {}
    for a, b in edges:
        adj.setdefault(a, []).append(b)
    seen: set[str] = set()
    todo = list(start)
    while todo:
        for b in adj.get(todo.pop(), []):
            if b not in seen:
                seen.add(b)
                todo.append(b)
    return seen


def test_reached_follows_chains():
    assert _reached([("a", "b"), ("b", "c"), ("d", "a")], ["a"]) == {"b", "c"}


@pytest.mark.parametrize("package", ["lift3d_rl.deploy", "lift3d_rl.serve"])
def test_deploy_and_serve_import_nothing_from_training(graph, package):
    # a policy on a robot needs a run's files (lift3d_rl.runs), never the trainer: not
    # directly, and not through the modules it imports
    edges = _imports(graph)
    direct = sorted(f"{a} imports {b} at {_where(graph, a, b)}" for a, b in edges
                    if _matches(a, package) and _matches(b, "lift3d_rl.training"))
    assert not direct, f"{package} imports the trainer:\n  " + "\n  ".join(direct)
    reached = _reached(edges, [m for m in graph.modules if _matches(m, package)])
    trainer = sorted(m for m in reached if _matches(m, "lift3d_rl.training"))
    assert not trainer, f"{package} reaches the trainer through its imports: {trainer}"


@pytest.mark.parametrize("package", sorted(SUBLAYERS))
def test_no_upward_import_inside_a_package(graph, package):
    def floor(module: str) -> int | None:  # a subpackage's facade (its __init__) has none
        return None if _is_package(module) else _floor(package, module)

    # every module of the package, those of its subpackages too (``data.recordings.cli``)
    children = sorted(m for m in graph.modules
                      if m.startswith(package + ".") and not _is_package(m))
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
    # string imports count: a registry that loads a module by name imports it at run time
    loops = _cycles(sorted(set(_imports(graph)) | set(string_imports(graph))))
    assert not loops, "import loops (each line: modules that import each other):\n  " + \
        "\n  ".join(" <-> ".join(c) for c in loops)


def _readme_layers() -> dict[str, set[str]]:
    """docs/architecture.md's "### The layers" table: layer -> the modules and packages
    (``envs/``) of its second column (characters 14 to 46; a row's continuation lines leave
    the first column blank; parentheses are comments)."""
    text = (REPO / "docs" / "architecture.md").read_text()
    block = re.search(r"^### The layers\n.*?^```text\n(.*?)^```", text, re.S | re.M)
    assert block, 'docs/architecture.md has no "### The layers" section with a ```text table'
    table: dict[str, set[str]] = {}
    layer = ""
    for line in block.group(1).splitlines():
        layer = line[:14].strip() or layer
        names = re.sub(r"\([^)]*\)", "", line[14:46])
        table.setdefault(layer, set()).update(re.findall(r"[A-Za-z_][\w/]*", names))
    return table


def _contract_names() -> dict[str, set[str]]:
    """LAYERS as docs/architecture.md shows it: a package as ``name/``, a module as
    ``name``, the root package's own ``__init__`` as ``__init__``."""
    def shown(name: str) -> str:
        if name == ROOT:
            return "__init__"
        rel = name.removeprefix(ROOT + ".").replace(".", "/")
        return rel + "/" if (SRC / name.replace(".", "/")).is_dir() else rel

    return {layer: {shown(n) for n in names} for layer, names in LAYERS}


def test_readme_layer_table_matches_the_contract():
    table, contract = _readme_layers(), _contract_names()
    assert list(table) == [name for name, _ in reversed(LAYERS)], \
        "docs/architecture.md's layer table: one row per layer of LAYERS, the top floor first"
    wrong = [f"{layer}: docs/architecture.md lists {sorted(table[layer] - names)}, "
             f"tests/test_architecture.py LAYERS lists {sorted(names - table[layer])}"
             for layer, names in contract.items() if table.get(layer) != names]
    assert not wrong, ("docs/architecture.md '### The layers' differs from LAYERS:\n  "
                       + "\n  ".join(wrong))


LONG_MODULE, LONG_FUNCTION = 450, 60  # lines (docs/architecture.md, "Sizes")


def _sizes() -> tuple[list[str], list[str]]:
    modules, functions = [], []
    for path in sorted(SRC.rglob("*.py")):
        text = path.read_text()
        rel = path.relative_to(SRC)
        if len(text.splitlines()) > LONG_MODULE:
            modules.append(f"{rel} ({len(text.splitlines())} lines)")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > LONG_FUNCTION:
                    functions.append(f"{rel}::{node.name} ({n} lines)")
    return modules, functions


def test_modules_and_functions_stay_small():
    modules, functions = _sizes()
    assert not modules, f"modules over {LONG_MODULE} lines (split them): {modules}"
    assert not functions, f"functions over {LONG_FUNCTION} lines (split them): {functions}"
