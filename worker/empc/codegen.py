"""Compile CasADi Functions to a shared library with the system C compiler, cached on disk.

The cache key is a hash of the generated C source (which is a function of the whole problem
definition), the CasADi version and the compiler command, so a changed problem never loads stale
code. Several worker processes may start at once: each compiles into a private temporary file and
publishes it with an atomic ``os.replace``; a reader either sees no library or a complete one.

Without a C compiler (or when compilation fails) the uncompiled Functions are returned with a
warning: results are identical, only slower.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import casadi as ca
import numpy as np

CACHE_DIR_ENV = "EMPC_CACHE_DIR"
COMPILER_ENV = "EMPC_CC"  # overrides the compiler; set to an empty string to disable compiling
COMPILE_FLAGS: tuple[str, ...] = ("-O2", "-fPIC", "-shared")
COMPILE_TIMEOUT_S = 600.0

_loaded: dict[str, dict[str, ca.Function]] = {}
_lock = threading.Lock()


class CompilationWarning(UserWarning):
    """Compiled code was unavailable; the (slower) CasADi virtual machine is used instead."""


class CompilationUnavailable(RuntimeError):
    """No compiled library could be produced (no compiler, or the build failed)."""


def cache_dir() -> Path:
    configured = os.environ.get(CACHE_DIR_ENV)
    base = Path(configured) if configured else Path.home() / ".cache" / "empc"
    return base / f"casadi-{ca.CasadiMeta.version()}"


def find_compiler() -> str | None:
    if COMPILER_ENV in os.environ:
        chosen = os.environ[COMPILER_ENV].strip()
        return shutil.which(chosen) if chosen else None
    for candidate in ("gcc", "cc", "clang"):
        path = shutil.which(candidate)
        if path:
            return path
    return None


def generate_source(functions: Sequence[ca.Function], module_name: str) -> str:
    """The C source of ``functions`` (one translation unit) as text."""
    with tempfile.TemporaryDirectory(prefix="empc-codegen-") as workdir:
        generator = ca.CodeGenerator(f"{module_name}.c", {"with_header": False})
        for function in functions:
            generator.add(function)
        # The prefix argument writes into workdir (no chdir: other threads may be running).
        generator.generate(workdir + os.sep)
        return (Path(workdir) / f"{module_name}.c").read_text()


def _compile(source: str, target: Path, compiler: str) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="empc-build-", dir=target.parent) as build_dir:
        source_path = Path(build_dir) / "module.c"
        source_path.write_text(source)
        built = Path(build_dir) / "module.so"
        command = [compiler, *COMPILE_FLAGS, "-o", str(built), str(source_path), "-lm"]
        completed = subprocess.run(
            command, capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S, check=False
        )
        if completed.returncode != 0 or not built.exists():
            raise RuntimeError(f"{' '.join(command)} failed: {completed.stderr.strip()[:2000]}")
        os.replace(built, target)  # atomic publish: concurrent readers never see half a file


def library_path(source: str, module_name: str, compiler: str) -> Path:
    """Where the library of ``source`` is cached: keyed by CasADi, compiler, flags and source."""
    key_material = "\n".join([ca.CasadiMeta.version(), compiler, *COMPILE_FLAGS, source])
    digest = hashlib.sha256(key_material.encode()).hexdigest()[:20]
    return cache_dir() / f"{module_name}-{digest}.so"


def compile_source(source: str, module_name: str) -> Path:
    """The shared library built from the C ``source``, compiled once and cached on disk.

    Raises ``CompilationUnavailable`` (with the reason) when there is no compiler or the build
    fails; callers fall back to an uncompiled path and say so.
    """
    compiler = find_compiler()
    if compiler is None:
        raise CompilationUnavailable("no C compiler found")
    library = library_path(source, module_name, compiler)
    with _lock:
        if not library.exists():
            try:
                _compile(source, library, compiler)
            except (OSError, RuntimeError, subprocess.SubprocessError) as error:
                raise CompilationUnavailable(f"compiling {module_name} failed: {error}") from error
    return library


def compile_functions(
    functions: Sequence[ca.Function], module_name: str, *, enabled: bool = True
) -> dict[str, ca.Function]:
    """``{name: Function}`` backed by compiled code when possible, else the given Functions."""
    plain = {function.name(): function for function in functions}
    if not enabled:
        return plain
    if find_compiler() is None:
        warnings.warn(
            "no C compiler found: using CasADi's uncompiled virtual machine (slower)",
            CompilationWarning,
            stacklevel=2,
        )
        return plain
    source = generate_source(functions, module_name)
    try:
        library = compile_source(source, module_name)
        key = str(library)
        with _lock:
            if key not in _loaded:
                _loaded[key] = {name: ca.external(name, key) for name in plain}
            return _loaded[key]
    except (CompilationUnavailable, OSError, RuntimeError) as error:
        warnings.warn(
            f"compiling {module_name} failed, using CasADi's virtual machine: {error}",
            CompilationWarning,
            stacklevel=2,
        )
        return plain


class NumericFunction:
    """Fast numeric evaluation of a CasADi Function through its zero-copy buffer interface.

    ``__call__`` copies the arguments into preallocated input arrays, evaluates, and returns the
    preallocated output arrays (shaped like the outputs, column-major as CasADi stores them). The
    returned arrays are overwritten by the next call: copy what must survive it. All outputs must
    be dense (``ca.densify``).
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._buffer, self._evaluate = function.buffer()
        self._inputs = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self._flat_outputs = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        for index, array in enumerate(self._inputs):
            # CasADi's Python binding takes the buffer alone (its size is implied).
            self._buffer.set_arg(index, memoryview(array))  # type: ignore[call-arg, arg-type]
        for index, array in enumerate(self._flat_outputs):
            if function.nnz_out(index) != function.numel_out(index):
                raise ValueError(f"{function.name()} output {index} is sparse; densify it")
            self._buffer.set_res(index, memoryview(array))  # type: ignore[call-arg, arg-type]
        self._outputs = [
            array.reshape((function.size1_out(i), function.size2_out(i)), order="F")
            if function.size2_out(i) > 1
            else array
            for i, array in enumerate(self._flat_outputs)
        ]

    def __call__(self, *args: np.ndarray | float) -> list[np.ndarray]:
        # This runs in every environment step: the common case (a vector or a flat array) is one
        # slice assignment; a matrix (which numpy cannot broadcast into the flat buffer) is
        # flattened column-major, as CasADi stores it.
        for target, value in zip(self._inputs, args, strict=True):
            try:
                target[:] = value
            except ValueError:
                target[:] = np.asarray(value, dtype=float).ravel(order="F")
        self._evaluate()
        return self._outputs

    @property
    def inputs(self) -> list[np.ndarray]:
        """The preallocated (flat, column-major) input arrays: write into them in place, then
        ``evaluate()``; the fastest way to call from a hot loop (no per-call argument loop)."""
        return self._inputs

    @property
    def outputs(self) -> list[np.ndarray]:
        """The output arrays ``__call__`` returns, overwritten by every evaluation."""
        return self._outputs

    @property
    def evaluate(self) -> Callable[[], None]:
        """Evaluate on the current contents of ``inputs`` into ``outputs`` (valid while this
        object lives: it owns the buffer the arrays are bound to)."""
        return self._evaluate
