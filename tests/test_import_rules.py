"""The layering rule (README, Development), enforced on the source (static) and at import time.

- ``worker.empc`` and ``worker.agents`` import nothing from ``db`` or ``backend``;
- ``db`` imports neither ``backend`` nor ``worker``;
- ``backend`` may import ``db``, ``worker.config`` (and what that needs: ``worker.config.algorithms``) and
  ``worker.config.paper`` only, and importing ``backend`` never pulls torch or casadi.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# worker.config.paper: the paper's Table I numbers (imports nothing), served by GET /api/paper/table1.
ALLOWED_WORKER_MODULES_FOR_BACKEND = {
    "worker",
    "worker.config",
    "worker.config.algorithms",
    "worker.config.paper",
}


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append(node.module)
            found.extend(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def _sources(package: str) -> list[Path]:
    return sorted(
        p for p in (ROOT / package).rglob("*.py") if "migrations" not in p.parts or package == "db"
    )


def _top(name: str) -> str:
    return name.split(".")[0]


@pytest.mark.parametrize("package", ["worker/empc", "worker/agents"])
def test_science_imports_no_storage_or_api(package: str) -> None:
    for path in _sources(package):
        bad = [m for m in _imports(path) if _top(m) in {"db", "backend"}]
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_db_imports_neither_backend_nor_worker() -> None:
    for path in _sources("db"):
        bad = [m for m in _imports(path) if _top(m) in {"backend", "worker"}]
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_backend_imports_only_db_and_worker_config() -> None:
    for path in _sources("backend"):
        for module in _imports(path):
            if _top(module) == "worker":
                # "from worker.config import RunConfig" shows up as worker.config and
                # worker.config.RunConfig: allowed when the module part is allowed.
                parts = module.split(".")
                prefixes = {".".join(parts[:i]) for i in range(1, len(parts) + 1)}
                assert prefixes & (ALLOWED_WORKER_MODULES_FOR_BACKEND - {"worker"}), (
                    f"{path.relative_to(ROOT)} imports {module}"
                )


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
