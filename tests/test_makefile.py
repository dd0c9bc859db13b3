"""The Makefile's install logic and ``make doctor``, run for real in a throwaway directory.

The directory holds copies of the Makefile, ``.ci/`` and ``pyproject.toml``; ``PATH`` holds only
the few system tools the recipes use, plus stub ``python``/``chromium``/``apt-get`` scripts that
log how they were called. So each test decides which tools this "machine" has.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CPU_INDEX = "https://download.pytorch.org/whl/cpu"
TOOLS = ("make", "sh", "bash", "sed", "rm", "touch", "mkdir", "cp", "cat", "df", "awk", "id",
         "ls", "dirname", "basename", "env", "head", "tr")  # fmt: skip
# A python that reports VERSION, makes a venv of itself, logs every call (pip included), and
# whose pytest collects nothing.
STUB_PYTHON = """#!/bin/sh
echo "$(basename "$0") $*" >> "$STUB_LOG"
case "$1" in
    -c) case "$2" in *version_info*) echo {version} ;; esac ;;
    -m) if [ "$2" = venv ]; then mkdir -p "$3/bin" && cp "$0" "$3/bin/python"; fi
        if [ "$2" = pytest ]; then exit 5; fi ;;  # "no test collected"
esac
"""


class Machine:
    def __init__(self, root: Path) -> None:
        self.project = root / "project"
        self.bin = root / "bin"
        self.log = root / "calls.log"
        self.bin.mkdir()
        (self.project / ".ci").mkdir(parents=True)
        for name in ("Makefile", "pyproject.toml", "package.json", "package-lock.json"):
            shutil.copy(ROOT / name, self.project / name)
        for script in (ROOT / ".ci").iterdir():
            shutil.copy(script, self.project / ".ci" / script.name)
        for tool in TOOLS:
            found = shutil.which(tool)
            assert found, tool
            (self.bin / tool).symlink_to(found)
        self.log.touch()

    def stub(self, name: str, text: str, where: Path | None = None) -> Path:
        path = (where or self.bin) / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        path.chmod(0o755)
        return path

    def python(self, name: str, version: str, where: Path | None = None) -> Path:
        return self.stub(name, STUB_PYTHON.format(version=version), where)

    def make(self, *arguments: str, merged: bool = False) -> subprocess.CompletedProcess[str]:
        """``make`` on this machine's PATH; ``merged``: stderr into stdout, in order."""
        env = {"PATH": str(self.bin), "STUB_LOG": str(self.log), "HOME": str(self.project)}
        return subprocess.run(
            ["make", "--no-print-directory", *arguments],
            cwd=self.project, env=env, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT if merged else subprocess.PIPE, text=True, timeout=60,
            executable=str(self.bin / "make"),
        )  # fmt: skip

    def calls(self) -> list[str]:
        return self.log.read_text().splitlines()


@pytest.fixture
def machine(tmp_path: Path) -> Machine:
    return Machine(tmp_path)


def test_a_wrong_python_stops_with_one_line(machine: Machine) -> None:
    machine.python("python3", "3.12")
    done = machine.make("install")
    assert done.returncode != 0
    ours = [line for line in done.stderr.splitlines() if not line.startswith("make: ***")]
    assert ours == [
        f"Python 3.11 is needed; found {machine.bin}/python3 (Python 3.12): install python3.11 "
        "(Debian/Ubuntu: sudo apt-get install python3.11 python3.11-venv) or pass "
        "PYTHON=/path/to/python3.11"
    ]
    assert not (machine.project / ".venv").exists()
    assert not any(" -m " in call for call in machine.calls())  # no venv, no pip


def test_no_python_at_all_stops_with_one_line(machine: Machine) -> None:
    done = machine.make("install")
    assert done.returncode != 0
    assert "found no python3.11 or python3 on PATH" in done.stderr


def test_python311_is_preferred_over_python3(machine: Machine) -> None:
    machine.python("python3", "3.12")
    machine.python("python3.11", "3.11")
    assert machine.make("install").returncode == 0
    assert "python3.11 -m venv .venv" in machine.calls()


def test_a_venv_of_another_python_is_rebuilt(machine: Machine) -> None:
    machine.python("python3.11", "3.11")
    machine.python("python", "3.10", where=machine.project / ".venv" / "bin")
    (machine.project / ".venv" / ".installed").touch()  # up to date by its timestamp
    done = machine.make("install")
    assert done.returncode == 0, done.stderr
    assert (
        "install: .venv was built with Python 3.10; rebuilding it with Python 3.11" in done.stdout
    )
    venv_python = machine.project / ".venv" / "bin" / "python"
    assert "echo 3.11" in venv_python.read_text()
    calls = machine.calls()
    assert "python3.11 -m venv .venv" in calls
    assert "python -m pip install -q -e .[dev]" in calls
    # Now the venv is right: a second install does nothing.
    machine.log.write_text("")
    again = machine.make("install")
    assert again.returncode == 0 and "rebuilding" not in again.stdout
    assert not any("pip" in call for call in machine.calls())


def test_torch_index_url_reaches_pips_command_line(machine: Machine) -> None:
    machine.python("python3.11", "3.11")
    assert machine.make("install", f"TORCH_INDEX_URL={CPU_INDEX}").returncode == 0
    calls = machine.calls()
    torch_call = f"python -m pip install -q --index-url {CPU_INDEX} torch==2.13.0"
    assert torch_call in calls
    # Torch first, from that index; then the project, whose torch==2.13.0 it then satisfies.
    assert calls.index(torch_call) < calls.index("python -m pip install -q -e .[dev]")


def test_without_torch_index_url_pip_uses_its_default_index(machine: Machine) -> None:
    machine.python("python3.11", "3.11")
    assert machine.make("install").returncode == 0
    assert not any("--index-url" in call for call in machine.calls())


def test_doctor_names_a_missing_chromium_and_the_tests_needing_it(machine: Machine) -> None:
    machine.python("python3.11", "3.11")
    done = machine.make("doctor")
    assert done.returncode == 0, done.stdout  # chromium is not needed by make serve
    lines = done.stdout.splitlines()
    where = lines.index(
        "  MISSING  chromium: the browser tests (tests/browser/, marker browser; make "
        "screenshots) skip without it"
    )
    assert lines[where + 1] == "           install: sudo apt-get install chromium"
    assert "MISSING  node/npm: the frontend lint" in done.stdout
    assert "torch    not installed yet" in done.stdout
    assert "  disk     " in done.stdout and " free in " in done.stdout

    machine.stub("chromium", "#!/bin/sh\n")
    assert "  ok       chromium" in machine.make("doctor").stdout


def test_doctor_fails_only_for_what_make_serve_needs(machine: Machine) -> None:
    machine.python("python3", "3.10")
    done = machine.make("doctor")
    assert done.returncode != 0
    assert "MISSING  Python 3.11: make serve and make test" in done.stdout
    assert "install: sudo apt-get install python3.11 python3.11-venv" in done.stdout
    assert "make serve cannot run" in done.stdout


def test_doctor_reports_the_torch_build(machine: Machine) -> None:
    machine.python("python3.11", "3.11")
    venv_python = machine.python("python", "3.11", where=machine.project / ".venv" / "bin")
    venv_python.write_text('#!/bin/sh\ncase "$2" in *torch*) echo "2.13.0+cpu CPU" ;; esac\n')
    assert "  torch    2.13.0+cpu CPU" in machine.make("doctor").stdout


def test_system_deps_says_what_it_installs_before_installing(machine: Machine) -> None:
    """As root (a stub ``id``), with chromium missing: the list and the reason come first."""
    (machine.bin / "id").unlink()
    machine.stub("id", "#!/bin/sh\necho 0\n")
    machine.stub("apt-get", '#!/bin/sh\necho "APT-GET $*" >&2\n')  # install's stdout is dropped
    machine.stub("gcc", "#!/bin/sh\n")
    done = machine.make("system-deps", merged=True)
    assert done.returncode == 0, done.stdout
    lines = done.stdout.splitlines()
    announce = next(i for i, line in enumerate(lines) if "installing with apt-get" in line)
    install = next(i for i, line in enumerate(lines) if line.startswith("APT-GET install"))
    assert announce < install
    assert "chromium" in lines[announce]
    assert any("chromium: the browser tests" in line for line in lines[announce:install])


def test_ci_runs_exactly_make_test() -> None:
    commands = [
        line.strip()
        for line in (ROOT / ".ci" / "run").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    assert commands[-1] == "make test"
    assert os.access(ROOT / ".ci" / "run", os.X_OK)


def test_readme_quick_start_has_the_two_commands_the_cpu_line_and_the_doctor() -> None:
    readme = (ROOT / "README.md").read_text()
    quick_start = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    commands = [line.strip() for line in quick_start.splitlines() if line.startswith("    ")]
    assert commands == ["make serve", "make test", f"make serve TORCH_INDEX_URL={CPU_INDEX}"]
    assert quick_start.index("`make doctor`") < quick_start.index("    make serve")
    assert "2.13.0 CPU build" not in readme  # the default index's torch is the CUDA build
    assert CPU_INDEX in (ROOT / "Makefile").read_text()


def test_make_lint_runs_the_lint_tests_checks() -> None:
    """One definition (tests/lint.py): make lint runs it; the lint tests run its checks."""
    makefile = (ROOT / "Makefile").read_text()
    recipe = makefile.split("\nlint: install\n", 1)[1].split("\n\n", 1)[0].strip()
    assert recipe == "$(BIN)/python -m tests.lint"
    for test in ("test_code_quality.py", "test_frontend_lint.py"):
        assert "from tests import lint" in (ROOT / "tests" / test).read_text()


def test_make_test_quick_leaves_out_the_slow_and_browser_tests() -> None:
    makefile = (ROOT / "Makefile").read_text()
    assert "QUICK_MARKERS := not slow and not browser" in makefile
    recipe = makefile.split("\ntest-quick: install\n", 1)[1].split("\n\n", 1)[0]
    assert "-m '$(QUICK_MARKERS)'" in recipe
    whole = makefile.split("\ntest: install system-deps\n", 1)[1].split("\n\n", 1)[0]
    assert "-m pytest" in whole and " -m '" not in whole  # make test: the whole suite


def test_make_test_quick_runs_the_quick_markers_and_fails_when_nothing_is_collected(
    machine: Machine,
) -> None:
    machine.python("python3.11", "3.11")
    done = machine.make("test-quick")
    assert done.returncode != 0 and "pytest collected no tests" in done.stderr
    pytest_calls = [call for call in machine.calls() if "-m pytest" in call]
    assert pytest_calls == [
        "python -m pytest -n 2 --dist loadfile -m not slow and not browser --durations=10 -q"
    ]
