"""The layering of the project's packages, and no import cycle, enforced on the source (static,
from the AST: module-level and function-level imports alike) and at import time.

The layers, from the bottom (a layer imports only from the layers it names):

- ``db``: nothing of ours (the queue, the schema, the stores);
- ``worker.config``: nothing of ours (RunConfig, the algorithm registry and its plugins, the grids,
  the paper's numbers, the records a run reports): the light contract every other layer shares;
- the science, ``worker.empc`` and ``worker.agents``: ``worker.config`` only;
- ``worker.runner`` (the worker loop, the Ray dispatcher and what runs one claimed run):
  ``worker.config``, the science and ``db``;
- ``worker.client`` (the Python REST client): nothing of ours, so it works against any server;
- the report (``worker.report``): ``worker.config``,
  ``worker.client`` and ``worker.runner.machine`` (the machine line under its figures);
- ``backend``: ``db`` and ``worker.config`` only, and importing it never pulls torch or casadi;
- ``worker.cli`` (every ``empc`` subcommand): anything; nothing else imports from it.

``worker.cli.serve`` (``empc serve``) runs the backend's app and starts its workers as processes
(``python -m worker.cli worker``), never by import.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("worker", "db", "backend")

SCIENCE = ("worker.empc", "worker.agents")
REPORT = ("worker.report",)
# layer -> the modules (prefixes) that make it up
LAYERS: dict[str, tuple[str, ...]] = {
    "db": ("db",),
    "config": ("worker.config",),
    "science": SCIENCE,
    "runner": ("worker.runner",),
    "client": ("worker.client",),
    "report": REPORT,
    "backend": ("backend",),
    "cli": ("worker.cli",),
}
# layer -> what it may import of ours besides itself (prefixes); None: anything
MAY_IMPORT: dict[str, tuple[str, ...] | None] = {
    "db": (),
    "config": (),
    "science": ("worker.config",),
    "runner": ("worker.config", *SCIENCE, "db"),
    "client": (),
    "report": ("worker.config", "worker.client", "worker.runner.machine"),
    "backend": ("db", "worker.config"),
    "cli": None,
}


def _within(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _project_modules() -> dict[str, Path]:
    return {
        _module_name(path): path
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
    }


MODULES = _project_modules()


def _resolve(name: str) -> str | None:
    """The project module ``name`` denotes: itself, or the longest enclosing module (an imported
    attribute, ``worker.config.RunConfig``, is its module's); None outside the project."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _imported(module: str, path: Path) -> Iterator[str]:
    """Every project module ``module`` imports, anywhere in its source (module level, inside
    functions, under ``TYPE_CHECKING``): an import is an edge wherever it is written."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            # "from a.b import c": the module a.b.c when c is one, else a.b
            names = [f"{base}.{alias.name}" for alias in node.names]
        else:
            continue
        for name in names:
            target = _resolve(name)
            if target is not None and target != module:
                yield target


GRAPH: dict[str, set[str]] = {module: set(_imported(module, p)) for module, p in MODULES.items()}


def _layer(module: str) -> str | None:
    for layer, prefixes in LAYERS.items():
        if any(_within(module, prefix) for prefix in prefixes):
            return layer
    return None


def test_every_module_is_in_a_layer() -> None:
    # worker/__init__.py is the namespace of the worker packages, empty.
    unplaced = [m for m in MODULES if _layer(m) is None and m != "worker"]
    assert not unplaced, f"modules in no layer (add them to LAYERS): {unplaced}"


@pytest.mark.parametrize("layer", list(LAYERS))
def test_each_layer_imports_only_what_it_may(layer: str) -> None:
    allowed = MAY_IMPORT[layer]
    if allowed is None:
        return
    bad = [
        f"{module} imports {target}"
        for module, targets in GRAPH.items()
        if _layer(module) == layer
        for target in sorted(targets)
        if _layer(target) != layer and not any(_within(target, p) for p in allowed)
    ]
    assert not bad, "\n".join(bad)


def test_nothing_imports_the_cli() -> None:
    bad = [
        f"{module} imports {target}"
        for module, targets in GRAPH.items()
        if _layer(module) != "cli"
        for target in targets
        if _layer(target) == "cli"
    ]
    assert not bad, "\n".join(bad)


def _cycle() -> list[str] | None:
    """One import cycle of the project's modules (a path that comes back to its start), if any."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(module: str) -> list[str] | None:
        state[module] = 1
        path.append(module)
        for target in sorted(GRAPH.get(module, ())):
            if state.get(target) == 1:
                return [*path[path.index(target) :], target]
            if target not in state and (found := visit(target)) is not None:
                return found
        path.pop()
        state[module] = 2
        return None

    for module in sorted(GRAPH):
        if module not in state and (found := visit(module)) is not None:
            return found
    return None


def test_no_import_cycle() -> None:
    # An edge is an import written in the source; importing a.b.c also runs a/b/__init__.py,
    # which is not an edge (a package's __init__ importing its own modules is no cycle).
    cycle = _cycle()
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_cycle_check_finds_a_cycle() -> None:
    # The check itself: a cycle added to the graph is found, and named.
    GRAPH["worker.config.algorithm_spec"].add("worker.config.plugins")
    try:
        found = _cycle()
    finally:
        GRAPH["worker.config.algorithm_spec"].discard("worker.config.plugins")
    assert found is not None and found[0] == found[-1]
    assert {"worker.config.algorithm_spec", "worker.config.plugins"} <= set(found)


def test_the_graph_sees_function_level_imports() -> None:
    # worker.runner.worker_loop imports no CLI; worker.cli.worker imports the loop inside main().
    assert "worker.runner.worker_loop" in GRAPH["worker.cli.worker"]
    assert "worker.runner.ray_dispatcher" in GRAPH["worker.cli.worker"]


def test_importing_backend_pulls_no_torch_or_casadi() -> None:
    code = (
        "import importlib, json, pkgutil, sys\n"
        "import backend\n"
        "for m in pkgutil.walk_packages(backend.__path__, 'backend.'):\n"
        "    importlib.import_module(m.name)\n"
        "import worker.config\n"
        "heavy = sorted(n for n in sys.modules if n.split('.')[0] in {'torch', 'casadi', 'stable_baselines3', 'sb3_contrib', 'gymnasium'})\n"
        "print(json.dumps(heavy))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    heavy = json.loads(out.stdout.strip().splitlines()[-1])
    assert heavy == [], f"importing backend loaded {heavy}"
