"""The whole NMPC solve as one compiled C call: ``sqp_c/sqp.c`` around CasADi-generated C.

One call per solve does what ``sqp_python.PythonSQP.solve`` and ``worker.empc.dense_qp`` do in Python: the
warm-start shift (or the cold guess), the Gauss-Newton SQP iterations with the l1-merit line
search, the box QP (primal-dual active set finished by a primal active set) or the rate-bounded
QP, the termination tests, and the exact clipping of the plan into the bounds. The model and cost
derivatives are the CasADi Functions of ``mpc_problem.stage_functions`` generated as C (the same RK4 step
and tracking error the Python path condenses symbolically; the step's Jacobians by the structured
sensitivity recursion, equal to CasADi's AD to rounding); the hand-written driver is appended
after a prelude of ``#define``s holding the sizes and the algorithm's constants, taken from the
Python modules so that each constant has one definition. The translation unit is compiled and
cached by ``codegen.compile_source`` (keyed by a hash of the whole source), loaded with ctypes.

Python keeps what is rare or needs CasADi's solver plugins: IPOPT when both SQP attempts fail,
and the failure report. Why C rather than CasADi's own code generation of the loop: the loop has
data-dependent control flow (active sets, backtracking) that CasADi expresses only through its
``conic``/``nlpsol`` plugins, which do not generate this algorithm; hand-written C mirrors the
Python reference branch for branch, so the two give the same plans (tested).
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from worker.empc.codegen import CompilationUnavailable, compile_source, generate_source
from worker.empc.vehicle import INPUT_SIZE, STATE_SIZE

DRIVER_SOURCE = Path(__file__).with_name("sqp_c") / "sqp.c"
MODULE_NAME = "empc_sqp"
FUNCTION_PREFIX = "empc_sqp"  # the stage and track Functions are named <prefix>_stage / _track

# Status codes of sqp.c -> the status strings of the Python path.
STATUS_NAMES = {
    1: "sqp_converged",
    2: "sqp_non_finite",
    3: "sqp_qp_failed",
    4: "sqp_line_search_failed",
    5: "sqp_max_iterations",
}
SOLVED, NOT_SOLVED, NON_FINITE_INPUT = 1, 0, -1

_libraries: dict[str, ctypes.CDLL] = {}
_lock = threading.Lock()


class _Buffers(ctypes.Structure):
    """``empc_sqp_buffers`` of sqp.c: pointers into the instance's numpy arrays."""

    _fields_ = (
        ("settings", ctypes.c_void_p),
        ("state", ctypes.c_void_p),
        ("x0", ctypes.c_void_p),
        ("u_prev", ctypes.c_void_p),
        ("out", ctypes.c_void_p),
        ("info", ctypes.c_void_p),
        ("work", ctypes.c_void_p),
    )


@dataclass(frozen=True)
class ProblemData:
    """What sqp.c reads at run time (the settings array; see ``SET_*`` in sqp.c)."""

    bound: np.ndarray  # (2,) |T_f| (N*m), |beta_f| (rad)
    rate_bound: np.ndarray  # (2,) per-step rate bounds, inf when off (N*m, rad)
    q_initial: float  # weight of e(x_0)^2 (1/m^2)
    tracking_weights: np.ndarray  # (p,) weights of e(x_k)^2, k = 1..p (1/m^2)
    input_weights: np.ndarray  # (2p,) weights of each input squared (1/(N*m)^2, 1/rad^2)

    def settings(self) -> np.ndarray:
        return np.concatenate(
            [
                self.bound,
                self.rate_bound,
                [self.q_initial],
                self.tracking_weights,
                self.input_weights,
            ]
        ).astype(float)


def generate_sqp_source(
    stage: ca.Function, track: ca.Function, horizon: int, constants: dict[str, float]
) -> str:
    """The translation unit: CasADi's C of ``stage`` and ``track``, the prelude, the driver."""
    casadi_source = generate_source([stage, track], MODULE_NAME)
    prelude = sqp_prelude(stage, track, horizon, constants)
    return "\n".join([casadi_source, *prelude, "", DRIVER_SOURCE.read_text()])


def sqp_prelude(
    stage: ca.Function, track: ca.Function, horizon: int, constants: dict[str, float]
) -> list[str]:
    """The ``#define`` lines sqp.c reads (sizes, the algorithm's constants), after checking that
    ``stage`` and ``track`` have the names sqp.c calls."""
    expected = {f"{FUNCTION_PREFIX}_stage": stage, f"{FUNCTION_PREFIX}_track": track}
    for name, function in expected.items():
        if function.name() != name:
            raise ValueError(f"expected a Function named {name}, got {function.name()}")
    prelude = [
        "",
        "/* --- prelude written by worker/empc/compiled_sqp.py --- */",
        f"#define EMPC_STATE_SIZE {STATE_SIZE}",
        f"#define EMPC_INPUT_SIZE {INPUT_SIZE}",
        f"#define EMPC_HORIZON {int(horizon)}",
    ]
    for label, function in (("STAGE", stage), ("TRACK", track)):
        prelude += [
            f"#define EMPC_{label}_SZ_ARG {function.sz_arg()}",
            f"#define EMPC_{label}_SZ_RES {function.sz_res()}",
            f"#define EMPC_{label}_SZ_IW {function.sz_iw()}",
            f"#define EMPC_{label}_SZ_W {function.sz_w()}",
        ]
    for name, value in sorted(constants.items()):
        # repr of a Python float is a valid C double literal that round-trips exactly.
        literal = str(value) if isinstance(value, int) else repr(float(value))
        prelude.append(f"#define EMPC_{name} {literal}")
    return prelude


def _load(library: Path) -> ctypes.CDLL:
    with _lock:
        key = str(library)
        if key not in _libraries:
            loaded = ctypes.CDLL(key)
            loaded.empc_sqp_solve.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
            loaded.empc_sqp_solve.restype = ctypes.c_int
            loaded.empc_sqp_rollout.argtypes = [ctypes.c_void_p] * 3
            loaded.empc_sqp_rollout.restype = ctypes.c_int
            loaded.empc_sqp_layout.argtypes = [ctypes.c_void_p]
            loaded.empc_sqp_layout.restype = ctypes.c_int
            loaded.empc_sqp_box_qp.argtypes = [ctypes.c_void_p] * 6
            loaded.empc_sqp_box_qp.restype = ctypes.c_int
            loaded.empc_sqp_inequality_qp.argtypes = [ctypes.c_void_p] * 4 + [
                ctypes.c_int,
                ctypes.c_void_p,
                ctypes.c_void_p,
            ]
            loaded.empc_sqp_inequality_qp.restype = ctypes.c_int
            _libraries[key] = loaded
        return _libraries[key]


def _pointer(array: np.ndarray) -> int:
    return int(array.ctypes.data)


class CompiledSQP:
    """One NMPC's compiled solver: its own buffers (settings, warm-start state, outputs).

    ``run`` copies ``x0`` and ``u_prev`` into the input buffers and makes the single C call;
    the results are then in the views ``plan``, ``X``, ``cost``, ``iterate_U``, ``iterate_X``
    and ``attempts()``. The views are overwritten by the next call.
    """

    def __init__(self, library: Path, horizon: int, data: ProblemData) -> None:
        self.library = library
        self.horizon = horizon
        self._lib = _load(library)
        sizes = np.zeros(6, dtype=np.int32)
        self._lib.empc_sqp_layout(_pointer(sizes))
        n_settings, n_state, n_out, n_info, compiled_horizon, n_work = (int(v) for v in sizes)
        n_u, n_x = INPUT_SIZE * horizon, STATE_SIZE * horizon
        settings = data.settings()
        if compiled_horizon != horizon or n_settings != settings.size:
            raise ValueError(f"{library} was built for another problem size")
        self._settings = settings
        self._state = np.zeros(n_state)
        self.x0 = np.zeros(STATE_SIZE)
        self.u_prev = np.zeros(INPUT_SIZE)
        self._out = np.zeros(n_out)
        self._info = np.zeros(n_info, dtype=np.int32)
        self._work = np.zeros(n_work)
        self._buffers = _Buffers(
            _pointer(self._settings),
            _pointer(self._state),
            _pointer(self.x0),
            _pointer(self.u_prev),
            _pointer(self._out),
            _pointer(self._info),
            _pointer(self._work),
        )
        self._buffers_address = ctypes.addressof(self._buffers)
        self._solve = self._lib.empc_sqp_solve
        self._rollout = self._lib.empc_sqp_rollout
        # Views into the outputs (layout: OUT_* and ST_* in sqp.c).
        self.plan = self._out[:n_u].reshape(horizon, INPUT_SIZE)
        self.X = self._out[n_u : n_u + STATE_SIZE + n_x].reshape(horizon + 1, STATE_SIZE)
        cost_index = n_u + STATE_SIZE + n_x
        self._cost_index = cost_index
        self.iterate_U = self._out[cost_index + 1 : cost_index + 1 + n_u]
        self.iterate_X = self._out[cost_index + 1 + n_u :]
        self.previous_U = self._state[2 : 2 + n_u]
        self.previous_X = self._state[2 + n_u : 2 + n_u + n_x]

    @property
    def cost(self) -> float:
        return float(self._out[self._cost_index])

    def run(self, x0: np.ndarray, u_prev: np.ndarray, shift: int, max_iterations: int) -> int:
        """One solve: ``SOLVED``, ``NOT_SOLVED`` (Python tries IPOPT) or ``NON_FINITE_INPUT``."""
        self.x0[:] = x0
        self.u_prev[:] = u_prev
        return int(self._solve(self._buffers_address, shift, max_iterations))

    def attempts(self) -> list[tuple[str, int]]:
        """(status, iterations) of each SQP attempt of the last ``run`` (warm, then cold)."""
        info = self._info
        return [
            (STATUS_NAMES.get(int(info[1 + 2 * i]), "sqp_unknown"), int(info[2 + 2 * i]))
            for i in range(int(info[0]))
        ]

    @property
    def has_previous(self) -> bool:
        return bool(self._state[0])

    def reset(self) -> None:
        """Forget the previous plan and active set (the next solve starts cold)."""
        self._state[0] = 0.0
        self._state[1] = 0.0

    def store_previous(self, U: np.ndarray, X: np.ndarray) -> None:
        """Warm-start the next solve from a plan found elsewhere (IPOPT), without an active set."""
        self.previous_U[:] = U
        self.previous_X[:] = X
        self._state[0] = 1.0
        self._state[1] = 0.0

    def rollout(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """States x_1..x_p (6p,) of the MPC model from ``x0`` under ``U`` (2p,)."""
        x = np.ascontiguousarray(x0, dtype=float).reshape(STATE_SIZE)
        inputs = np.ascontiguousarray(U, dtype=float).reshape(INPUT_SIZE * self.horizon)
        X = np.empty(STATE_SIZE * self.horizon)
        self._rollout(_pointer(x), _pointer(inputs), _pointer(X))
        return X

    # --- the QP solvers alone (tests compare them with worker.empc.dense_qp) ---------------

    def _check_size(self, gradient: np.ndarray) -> None:
        if gradient.shape != (INPUT_SIZE * self.horizon,):
            raise ValueError(f"the compiled QP has {INPUT_SIZE * self.horizon} variables")

    def box_qp(
        self,
        hessian: np.ndarray,
        gradient: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        initial: np.ndarray | None = None,
    ) -> tuple[np.ndarray, bool]:
        """``dense_qp.solve_box_qp`` in C (2p variables): (x, success)."""
        self._check_size(gradient)
        arrays = [np.ascontiguousarray(a, dtype=float) for a in (hessian, gradient, lower, upper)]
        seed = None if initial is None else np.ascontiguousarray(initial, dtype=float)
        x = np.zeros(gradient.shape[0])
        ok = self._lib.empc_sqp_box_qp(
            *(_pointer(a) for a in arrays), None if seed is None else _pointer(seed), _pointer(x)
        )
        return x, bool(ok)

    def inequality_qp(
        self,
        hessian: np.ndarray,
        gradient: np.ndarray,
        constraints: np.ndarray,
        limits: np.ndarray,
        feasible_start: np.ndarray,
    ) -> tuple[np.ndarray, bool]:
        """``dense_qp.solve_inequality_qp`` in C (2p variables, at most 8p rows)."""
        self._check_size(gradient)
        H, g, C, d, start = (
            np.ascontiguousarray(a, dtype=float)
            for a in (hessian, gradient, constraints, limits, feasible_start)
        )
        x = np.zeros(g.shape[0])
        ok = self._lib.empc_sqp_inequality_qp(
            _pointer(H),
            _pointer(g),
            _pointer(C),
            _pointer(d),
            C.shape[0],
            _pointer(start),
            _pointer(x),
        )
        return x, bool(ok)


def build_compiled_sqp(
    stage: ca.Function,
    track: ca.Function,
    horizon: int,
    constants: dict[str, float],
    data: ProblemData,
) -> CompiledSQP:
    """Generate, compile (or find in the cache) and load the solver; raises
    ``codegen.CompilationUnavailable`` when no library can be built."""
    source = generate_sqp_source(stage, track, horizon, constants)
    library = compile_source(source, MODULE_NAME)
    try:
        return CompiledSQP(library, horizon, data)
    except (OSError, AttributeError, ValueError) as error:  # a foreign or damaged library
        raise CompilationUnavailable(f"loading {library.name} failed: {error}") from error
