"""IPOPT on compiled NLP functions: the same problem, its functions evaluated by C code.

IPOPT is the NMPC's fallback when both SQP attempts fail. That is rare on the path, but a policy
that lets the car drift far off it (LSTD-Q early in training, say) meets such states often, and
there IPOPT runs to its iteration limit: 100 iterations, about 140 ms, two thirds of it in CasADi's
virtual machine evaluating the expanded Hessian of the Lagrangian, the constraint Jacobian and the
constraints. CasADi generates C for the solver's NLP functions, and ``nlpsol`` loads an NLP from
the compiled library: the same functions doing the same operations in the same order, so IPOPT
takes the same steps (bitwise on x86-64, where the compiler contracts no multiply-adds: tested) in
about 40 % of the time.

The generated source is large (3.4 MB at horizon 5: the expanded Hessian), so compiling takes
about a minute. A run must not wait for it: the first process that needs IPOPT and finds no
library starts a detached builder (``python -m worker.empc.compiled_ipopt SOURCE LIBRARY``, at
``BUILD_NICENESS``) and goes on with the uncompiled solver; it looks for the library again every
``RECHECK_INTERVAL_S`` and switches once it is there (the solves are the same either way). One
builder per machine at a time, whatever library it builds (a lock file in the cache: each build
takes a core and a gigabyte, and a machine may run problems of several horizons); a process whose
library is still missing when the lock is free starts the next one. The library is published
atomically by ``codegen.compile_source`` into the same on-disk cache as the compiled SQP, keyed
by a hash of the source. A build that fails leaves a ``.failed`` file with the compiler's message,
and nobody tries that library again.
"""

from __future__ import annotations

import fcntl
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import casadi as ca

from worker.empc.codegen import (
    CompilationUnavailable,
    compile_source,
    find_compiler,
    generate_source,
    library_path,
)

MODULE_NAME = "empc_ipopt_nlp"
RECHECK_INTERVAL_S = 30.0  # how often a process on the uncompiled IPOPT looks for the library
BUILD_NICENESS = 10  # the builder yields the cores to training runs
LOCK_SUFFIX = ".lock"
FAILED_SUFFIX = ".failed"
SOURCE_SUFFIX = ".c"
# nlpsol options that shape the symbolic problem; a library-backed NLP has none to shape.
SYMBOLIC_OPTIONS = frozenset({"expand"})


def problem_source(solver: ca.Function) -> str:
    """The C source of an IPOPT solver's NLP: its oracle and the derived functions (nlp_f,
    nlp_g, nlp_grad_f, nlp_jac_g, nlp_hess_l, ...), as ``nlpsol`` loads them from a library."""
    functions = [solver.oracle(), *(solver.get_function(name) for name in solver.get_function())]
    return generate_source(functions, MODULE_NAME)


def load_solver(library: Path, name: str, options: dict[str, Any]) -> ca.Function:
    """IPOPT on the NLP compiled into ``library``, with the uncompiled solver's options."""
    kept = {key: value for key, value in options.items() if key not in SYMBOLIC_OPTIONS}
    return ca.nlpsol(name, "ipopt", str(library), kept)


def _marker(library: Path, suffix: str) -> Path:
    return library.with_name(library.name + suffix)


def build_lock(library: Path) -> Path:
    """The lock file that a builder of any library in ``library``'s cache holds while compiling."""
    return library.parent / f"{MODULE_NAME}{LOCK_SUFFIX}"


def build_in_progress(library: Path) -> bool:
    """Whether a builder (of this library or another) holds the cache's build lock now."""
    lock = build_lock(library)
    if not lock.exists():
        return False
    with open(lock, "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle, fcntl.LOCK_UN)
    return False


def start_build(source: str, library: Path) -> subprocess.Popen[bytes]:
    """Write ``source`` beside ``library`` and start the detached builder that compiles it."""
    library.parent.mkdir(parents=True, exist_ok=True)
    source_path = _marker(library, SOURCE_SUFFIX)
    with tempfile.NamedTemporaryFile(
        "w", dir=library.parent, prefix=".source-", suffix=SOURCE_SUFFIX, delete=False
    ) as handle:
        handle.write(source)
    os.replace(handle.name, source_path)  # atomic: the builder never reads half a file
    return subprocess.Popen(
        [sys.executable, "-m", "worker.empc.compiled_ipopt", str(source_path), str(library)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # outlives the run that started it
        close_fds=True,
    )


def build(source_path: Path, library: Path) -> int:
    """The builder: compile the source into ``library`` unless another builder holds the
    cache's lock (0: asked again later) or the library exists (0). 1 when the build failed."""
    library.parent.mkdir(parents=True, exist_ok=True)
    with open(build_lock(library), "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return 0  # another builder is compiling (this library or another)
        if library.exists():
            return 0
        if _marker(library, FAILED_SUFFIX).exists() or not source_path.exists():
            return 1  # an earlier builder failed on it (and removed the source)
        source = source_path.read_text()
        try:
            built = compile_source(source, MODULE_NAME)
        except CompilationUnavailable as error:
            _marker(library, FAILED_SUFFIX).write_text(str(error))
            return 1
        finally:
            source_path.unlink(missing_ok=True)
        if built != library:  # another compiler or CasADi than the process that asked
            _marker(library, FAILED_SUFFIX).write_text(f"built {built}, expected {library}")
            return 1
    return 0


def compile_now(solver: ca.Function) -> Path | None:
    """Build the library of ``solver``'s NLP in this process and wait for it (benchmarks, which
    must not time the uncompiled fallback while a builder runs); its path, or None without a
    compiler or when the build failed (``.failed`` beside it then says why)."""
    compiler = find_compiler()
    if compiler is None:
        return None
    source = problem_source(solver)
    library = library_path(source, MODULE_NAME, compiler)
    library.parent.mkdir(parents=True, exist_ok=True)
    with open(build_lock(library), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # after a builder that is on it (or on another library)
        if not library.exists():
            try:
                compile_source(source, MODULE_NAME)
            except CompilationUnavailable as error:
                _marker(library, FAILED_SUFFIX).write_text(str(error))
                return None
    return library


class CompiledIpopt:
    """The compiled counterpart of one uncompiled IPOPT solver, once its library exists.

    ``solver()`` returns None until then; the first call finds the library's path (generating
    the source: about 0.4 s at horizon 5) and, when it is missing, starts the builder; later
    calls look again at most every ``RECHECK_INTERVAL_S``.
    """

    def __init__(self, plain: ca.Function, options: dict[str, Any]) -> None:
        self._plain = plain
        self._options = dict(options)
        self._library: Path | None = None
        self._source: str | None = None
        self._next_check = 0.0
        self.builder: subprocess.Popen[bytes] | None = None
        self.note = "not looked for yet"

    def solver(self) -> ca.Function | None:
        now = time.monotonic()
        if now < self._next_check:
            return None
        self._next_check = now + RECHECK_INTERVAL_S
        if self._library is None:
            compiler = find_compiler()
            if compiler is None:
                self._next_check = math.inf
                self.note = "no C compiler"
                return None
            self._source = problem_source(self._plain)
            self._library = library_path(self._source, MODULE_NAME, compiler)
        if self._library.exists():
            self._source = None
            self._next_check = math.inf
            self.note = f"compiled ({self._library.name})"
            return load_solver(self._library, self._plain.name(), self._options)
        failed = _marker(self._library, FAILED_SUFFIX)
        if failed.exists():
            self._next_check = math.inf
            self.note = f"build failed: {failed.read_text()[:500]}"
            return None
        idle = self.builder is None or self.builder.poll() is not None
        if idle and self._source is not None and not build_in_progress(self._library):
            # (Again when the last builder found the lock taken by another library's build.)
            self.builder = start_build(self._source, self._library)
            self.note = "building"
        return None


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python -m worker.empc.compiled_ipopt SOURCE LIBRARY", file=sys.stderr)
        return 2
    os.nice(BUILD_NICENESS)
    return build(Path(argv[0]), Path(argv[1]))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
