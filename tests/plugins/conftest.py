"""Fixtures of the plugin tests: the template plugin and the test plugins installed into
throwaway directories, used by subprocesses through ``PYTHONPATH`` (this process's algorithm
registry never sees them, so no other test does).

The template (``examples/trigger-plugin``) is installed by pip from a copy (the build writes
``build/`` beside its sources), offline: ``--no-index --no-build-isolation`` with the venv's
setuptools. The test plugins get a hand-written dist-info (``METADATA`` and
``entry_points.txt``), which is all ``importlib.metadata`` reads.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TEMPLATE_PLUGIN = ROOT / "examples" / "trigger-plugin"
TEST_PACKAGE = Path(__file__).resolve().parent / "packages" / "empc_test_plugins"
TEMPLATE_ALGORITHM = "error_growth"

# Entry-point name -> object. count_learner and missing_policy have valid metadata; the rest
# must be reported unavailable, each for its own reason.
TEST_ENTRY_POINTS = {
    "count_learner": "empc_test_plugins.specs:count_learner",
    "missing_policy": "empc_test_plugins.specs:missing_policy",
    "not_a_spec": "empc_test_plugins.specs:not_a_spec",
    "bad_hyperparameters": "empc_test_plugins.bad_model:plugin",
    "broken_import": "empc_test_plugins.missing_dependency:plugin",
    "always": "empc_test_plugins.specs:count_learner",  # a built-in's name
}
UNAVAILABLE_REASONS = {
    "not_a_spec": "not a worker.config.plugins.TriggerPolicyPlugin",
    "bad_hyperparameters": "every field needs a default",
    "broken_import": "empc_package_that_is_not_installed",
    "always": "is taken",
}


@pytest.fixture(scope="session")
def template_plugin_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = tmp_path_factory.mktemp("template-plugin")
    source = work / "source"
    shutil.copytree(TEMPLATE_PLUGIN, source, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    target = work / "site"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--disable-pip-version-check",
            "--target",
            str(target),
            str(source),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert (target / "empc_error_growth" / "spec.py").exists()
    return target


@pytest.fixture(scope="session")
def test_plugins_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    target = tmp_path_factory.mktemp("test-plugins")
    shutil.copytree(TEST_PACKAGE, target / TEST_PACKAGE.name)
    dist_info = target / "empc_test_plugins-0.1.0.dist-info"
    dist_info.mkdir()
    (dist_info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: empc-test-plugins\nVersion: 0.1.0\n"
    )
    lines = [f"{name} = {value}" for name, value in TEST_ENTRY_POINTS.items()]
    (dist_info / "entry_points.txt").write_text(
        "[empc.trigger_policies]\n" + "\n".join(lines) + "\n"
    )
    return target


def plugin_env(*paths: Path, **extra: str) -> dict[str, str]:
    """The environment of a subprocess that finds the plugins installed in ``paths``."""
    env = dict(os.environ)
    for inherited in ("EMPC_DATABASE_URL", "EMPC_API_TOKEN", "EMPC_TEST_RUN_FUNCTION"):
        env.pop(inherited, None)  # the test decides these, not the developer's shell
    env["PYTHONPATH"] = os.pathsep.join([*(str(p) for p in paths), str(ROOT)])
    env.update(extra)
    return env


def empc(
    *argv: str, env: dict[str, str], timeout_s: float = 300
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "worker.cli", *argv],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
