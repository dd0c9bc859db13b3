"""IPOPT on compiled NLP functions (``worker.empc.compiled_ipopt``): the same solves as CasADi's
virtual machine, a detached build that runs never wait for, and a failed build not retried."""

from __future__ import annotations

import fcntl
from pathlib import Path

import numpy as np
import pytest

from worker.config import PAPER_INITIAL_STATE, MPCConfig, RunConfig
from worker.empc.codegen import find_compiler, library_path
from worker.empc.compiled_ipopt import (
    FAILED_SUFFIX,
    MODULE_NAME,
    build,
    build_in_progress,
    build_lock,
    compile_now,
    problem_source,
)
from worker.empc.nmpc import NMPC, MPCSolution

# Small problems, whose libraries compile in seconds (horizon 5: about a minute): horizon 1 for
# the build's mechanics; horizon 2, where IPOPT's iteration counts vary, for the solves.
HORIZON = 1
SOLVE_HORIZON = 2
BUILD_TIMEOUT_S = 600.0


@pytest.fixture(autouse=True)
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A private library cache, so every test starts without the compiled NLP."""
    directory = tmp_path / "cache"
    monkeypatch.setenv("EMPC_CACHE_DIR", str(directory))
    return directory


def _nmpc(*, compile: bool = True, max_iterations: int = 100, horizon: int = HORIZON) -> NMPC:
    mpc = MPCConfig(horizon=horizon, compile=compile, max_iterations=max_iterations)
    return NMPC(RunConfig(algorithm="always").scenario, mpc, method="ipopt")


def _states() -> list[tuple[np.ndarray, np.ndarray]]:
    """The paper's start and states far off the path (IPOPT needs many iterations there)."""
    x0 = np.array(PAPER_INITIAL_STATE, dtype=float)
    rng = np.random.default_rng(5)
    states = [(x0, np.zeros(2))]
    for _ in range(6):
        x = x0 + rng.normal(scale=[2.0, 1.5, 0.8, 1.0, 0.5, 0.5], size=6)
        states.append((x, rng.normal(scale=[50.0, 0.1], size=2)))
    return states


def _source(horizon: int = HORIZON) -> str:
    """The generated NLP source (of an uncompiled solver: asking never starts a build)."""
    return problem_source(_nmpc(compile=False, horizon=horizon)._ipopt_solver())


def _library(horizon: int = HORIZON) -> Path:
    compiler = find_compiler()
    assert compiler is not None, "these tests need a C compiler (Debian: gcc)"
    return library_path(_source(horizon), MODULE_NAME, compiler)


@pytest.fixture(scope="module")
def solve_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache holding the horizon-2 library, compiled once in this process (as the builder
    does) for the module's solve comparisons."""
    directory = tmp_path_factory.mktemp("solve-cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("EMPC_CACHE_DIR", str(directory))
        source = directory / "nlp.c"
        source.write_text(_source(SOLVE_HORIZON))
        library = _library(SOLVE_HORIZON)
        assert build(source, library) == 0 and library.exists() and not source.exists()
    return directory


def _same(a: MPCSolution, b: MPCSolution) -> None:
    np.testing.assert_array_equal(a.U, b.U)
    np.testing.assert_array_equal(a.X, b.X)
    assert (a.cost, a.success, a.status, a.iterations) == (
        b.cost,
        b.success,
        b.status,
        b.iterations,
    )


@pytest.mark.parametrize("max_iterations", [100, 4])
def test_compiled_nlp_gives_the_same_solves_bitwise(
    solve_cache: Path, monkeypatch: pytest.MonkeyPatch, max_iterations: int
) -> None:
    monkeypatch.setenv("EMPC_CACHE_DIR", str(solve_cache))
    reference = _nmpc(compile=False, max_iterations=max_iterations, horizon=SOLVE_HORIZON)
    compiled = _nmpc(max_iterations=max_iterations, horizon=SOLVE_HORIZON)
    solutions = []
    for x, u in _states():
        ours, theirs = compiled.solve(x, u), reference.solve(x, u)
        # the library found at once (the iteration cap is an option, not part of the NLP)
        assert compiled.ipopt_backend == "compiled" and reference.ipopt_backend == "casadi"
        _same(ours, theirs)
        solutions.append(ours)
    iterations = [s.iterations for s in solutions]
    if max_iterations == 4:  # the cap: the failure path reports the same last iterate
        assert any(not s.success for s in solutions)
    else:
        assert max(iterations) > 10 and len(set(iterations)) > 2  # not one easy solve repeated


def test_the_first_solve_starts_one_detached_build_and_later_solves_use_it(cache: Path) -> None:
    nmpc = _nmpc()
    x, u = _states()[1]
    first = nmpc.solve(x, u)  # uncompiled: the library is not there yet
    assert nmpc.ipopt_backend == "casadi"
    pending = nmpc._compiled_ipopt
    assert pending is not None and pending.builder is not None and pending.note == "building"
    assert pending.builder.wait(timeout=BUILD_TIMEOUT_S) == 0
    library = _library()
    assert library.exists() and not library.with_name(library.name + ".c").exists()
    assert list(cache.rglob(f"{MODULE_NAME}*.so")) == [library]

    nmpc.solve(x, u)  # before the next look: still uncompiled, and no second builder
    assert nmpc.ipopt_backend == "casadi" and pending.builder.returncode == 0
    pending._next_check = 0.0  # the recheck interval has passed
    _same(nmpc.solve(x, u), first)
    assert nmpc.ipopt_backend == "compiled"

    other = _nmpc()  # a new solver (another run) finds the library at once
    _same(other.solve(x, u), first)
    assert other.ipopt_backend == "compiled" and other._compiled_ipopt is None


@pytest.mark.filterwarnings("ignore::worker.empc.codegen.CompilationWarning")
def test_a_failed_build_is_recorded_and_not_retried(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EMPC_CC", "false")  # a "compiler" that always fails
    nmpc = _nmpc()
    x, u = _states()[1]
    nmpc.solve(x, u)
    pending = nmpc._compiled_ipopt
    assert pending is not None and pending.builder is not None
    assert pending.builder.wait(timeout=BUILD_TIMEOUT_S) == 1
    library = _library()
    assert library.with_name(library.name + FAILED_SUFFIX).read_text().startswith("compiling")
    pending._next_check = 0.0
    solution = nmpc.solve(x, u)
    assert solution.status.startswith("ipopt_") and nmpc.ipopt_backend == "casadi"
    assert pending.note.startswith("build failed") and pending._next_check == float("inf")

    other = _nmpc()
    other.solve(x, u)
    assert other._compiled_ipopt is not None and other._compiled_ipopt.builder is None


def test_a_builder_leaves_a_library_to_the_one_holding_its_lock(tmp_path: Path) -> None:
    source_text = "int empc_ipopt_nlp_probe(void) { return 1; }\n"  # any source: compiles fast
    compiler = find_compiler()
    assert compiler is not None
    library = library_path(source_text, MODULE_NAME, compiler)
    source = tmp_path / "nlp.c"
    source.write_text(source_text)
    library.parent.mkdir(parents=True, exist_ok=True)
    with open(build_lock(library), "a") as lock:  # a build (of any library) is running
        fcntl.flock(lock, fcntl.LOCK_EX)
        assert build_in_progress(library)
        assert build(source, library) == 0 and not library.exists()  # left to the lock holder
    assert not build_in_progress(library)
    assert build(source, library) == 0 and library.exists()
    assert not source.exists()  # the builder removes the source it compiled


def test_a_build_waits_while_another_librarys_build_holds_the_lock() -> None:
    nmpc = _nmpc()
    library = _library()
    library.parent.mkdir(parents=True, exist_ok=True)
    x, u = _states()[1]
    with open(build_lock(library), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        nmpc.solve(x, u)
        pending = nmpc._compiled_ipopt
        assert pending is not None and pending.builder is None  # not started while busy
    pending._next_check = 0.0
    nmpc.solve(x, u)
    assert pending.builder is not None and pending.builder.wait(timeout=BUILD_TIMEOUT_S) == 0
    assert library.exists()


def test_compile_now_builds_in_this_process_and_then_finds_the_library() -> None:
    solver = _nmpc(compile=False)._ipopt_solver()
    library = compile_now(solver)
    assert library == _library() and library.exists()
    assert not library.with_name(library.name + ".c").exists()
    modified = library.stat().st_mtime_ns
    assert compile_now(solver) == library and library.stat().st_mtime_ns == modified
    nmpc = _nmpc()  # through the solver: found at once, used by the next IPOPT solve
    assert nmpc.compile_ipopt_now() == library
    nmpc.solve(*_states()[1])
    assert nmpc.ipopt_backend == "compiled"


def test_without_compile_no_build_is_started(cache: Path) -> None:
    nmpc = _nmpc(compile=False)
    nmpc.solve(*_states()[1])
    assert nmpc._compiled_ipopt is None and nmpc.ipopt_backend == "casadi"
    assert not cache.exists() or not any(cache.rglob("*"))
