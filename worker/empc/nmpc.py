"""Nonlinear MPC of the path-following task (paper eqs. 6-8, reference-code cost and weights).

Problem (multiple shooting, horizon p, RK4 with ``rk4_substeps`` sub-steps per dt)::

    min  sum_{k=0}^{p-1} l(x_k, u_k)  +  w_T e(x_p)^2
    s.t. x_0 = x_hat,  x_{k+1} = F(x_k, u_k),  u_min <= u_k <= u_max,
         optional |u_k - u_{k-1}| <= Delta (u_{-1} = previously applied input)

with ``l`` the stage cost of ``worker.empc.cost`` and ``e`` the tracking error. The sum runs over
x_0..x_{p-1} as in the reference code (its controller library pairs x_k with u_k); the terminal
term is off by default (w_T = 0).

Solver: a Gauss-Newton SQP on the least-squares structure of the cost. At the current iterate
(x_1..x_p, u_0..u_{p-1}) the stage linearisations are condensed onto the input steps (10
variables); the box-constrained QP is solved by a primal-dual active-set method (finished by a
primal active set when it does not converge), or with rate bounds by a primal active-set method
for general inequalities, followed by a backtracking line search on an exact-penalty merit
function. The problem is built once; only x_0 and u_prev change between solves; each solve is
warm-started from the previous plan shifted by the steps elapsed since it was computed. IPOPT on
the same formulation is the reference (``method="ipopt"``) and the fallback when the SQP fails.

Two implementations of the same SQP: with ``mpc.compile`` (the default) the whole solve is one
call into compiled C (``worker.empc.compiled_sqp``, ``sqp_c/sqp.c``: shift, iterations, QP, line
search, termination); without a compiler, or with ``backend="python"``, the Python loop below
calls one compiled CasADi function per linearisation and ``worker.empc.dense_qp`` for the QP. The
Python loop is the reference the compiled one is tested against (same statuses, iteration
counts and plans to about 1e-12). ``NMPC.backend`` and ``NMPC.backend_note`` say which runs.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import casadi as ca
import numpy as np

from worker.config import MPCConfig, ScenarioConfig
from worker.empc import dense_qp
from worker.empc.codegen import (
    CompilationUnavailable,
    CompilationWarning,
    NumericFunction,
    compile_functions,
)
from worker.empc.compiled_ipopt import CompiledIpopt, compile_now
from worker.empc.compiled_sqp import (
    NON_FINITE_INPUT,
    SOLVED,
    CompiledSQP,
    ProblemData,
    build_compiled_sqp,
)
from worker.empc.cost import tracking_error
from worker.empc.dense_qp import solve_box_qp, solve_inequality_qp
from worker.empc.vehicle import (
    INPUT_SIZE,
    STATE_SIZE,
    VehicleParameters,
    rk4_step,
    vehicle_rhs_function,
)
from worker.empc.vehicle import model_parameters as vehicle_model_parameters

SolverMethod = Literal["sqp", "ipopt"]
SQPBackend = Literal["auto", "compiled", "python"]

STEP_TOLERANCE = 1e-7  # converged when every input step is below this fraction of its bound ...
STATE_STEP_TOLERANCE_M = 1e-7  # ... and every state correction below this (SI units)
INITIAL_MERIT_PENALTY = 1.0  # initial weight of the shooting defects' l1 norm in the merit function
PENALTY_DECREASE_SHARE = 0.5  # the penalty grows so that defects give this share of the decrease
ARMIJO_FRACTION = 1e-4
MAX_BACKTRACKS = 12
HESSIAN_REGULARISATION = 1e-10  # keeps the QP strictly convex when an input weight is zero

# The constants of the algorithm as the compiled solve (sqp_c/sqp.c) reads them: one definition
# each, here and in dense_qp, written into the generated C source (and so into its cache key).
_C_CONSTANTS: dict[str, float] = {
    "STEP_TOLERANCE": STEP_TOLERANCE,
    "STATE_STEP_TOLERANCE": STATE_STEP_TOLERANCE_M,
    "INITIAL_MERIT_PENALTY": INITIAL_MERIT_PENALTY,
    "PENALTY_DECREASE_SHARE": PENALTY_DECREASE_SHARE,
    "ARMIJO_FRACTION": ARMIJO_FRACTION,
    "MAX_BACKTRACKS": MAX_BACKTRACKS,
    "HESSIAN_REGULARISATION": HESSIAN_REGULARISATION,
    "PDAS_MAX_ITERATIONS": dense_qp.PDAS_MAX_ITERATIONS,
    "KKT_TOLERANCE": dense_qp.KKT_TOLERANCE,
    "MULTIPLIER_TOLERANCE": dense_qp.MULTIPLIER_TOLERANCE,
    "QP_STEP_TOLERANCE": dense_qp.STEP_TOLERANCE,
}


@dataclass(frozen=True)
class MPCSolution:
    """One MPC solve: the plan, its predicted states, and how the solve went."""

    U: np.ndarray  # (p, 2) planned inputs u_0..u_{p-1}: [T_f (N*m), beta_f (rad)]
    X: np.ndarray  # (p+1, 6) predicted states x_0 (= the measured state) .. x_p
    cost: float  # objective value of the plan
    success: bool
    status: str
    iterations: int  # SQP iterations (plus IPOPT iterations when it was used)
    solve_time_s: float  # wall time of the whole solve


@dataclass
class _Iterate:
    U: np.ndarray  # (2p,) inputs, u_k at [2k:2k+2]
    X: np.ndarray  # (6p,) states x_1..x_p, x_{k+1} at [6k:6k+6]


class _Linearisation(NamedTuple):
    """The Gauss-Newton QP data at one iterate (see ``_build_functions``)."""

    H: np.ndarray  # (2p, 2p) condensed Gauss-Newton Hessian J'J (+ a tiny regularisation)
    g: np.ndarray  # (2p,) condensed gradient J'r0
    S: np.ndarray  # (6p, 2p) sensitivity of the state steps to the input steps
    s: np.ndarray  # (6p,) state steps at zero input step (closing the shooting defects)
    cost: float  # objective at the iterate
    defect_l1: float  # sum of |shooting defects|
    model_cost: float  # Gauss-Newton model of the objective at zero input step

    def is_finite(self) -> bool:
        return (
            math.isfinite(self.cost)
            and math.isfinite(self.defect_l1)
            and bool(np.isfinite(self.H).all())
            and bool(np.isfinite(self.g).all())
        )


@dataclass
class _SolveOutcome:
    iterate: _Iterate
    cost: float
    converged: bool
    status: str
    iterations: int
    active_set: np.ndarray | None = field(default=None)


class NMPC:
    """``NMPC(scenario, mpc).solve(x0, u_prev) -> MPCSolution``; built once, solved many times."""

    def __init__(
        self,
        scenario: ScenarioConfig,
        mpc: MPCConfig,
        *,
        method: SolverMethod = "sqp",
        ipopt_fallback: bool = True,
        model_parameters: VehicleParameters | None = None,
        backend: SQPBackend = "auto",
        ipopt_options: dict[str, Any] | None = None,
    ) -> None:
        """``backend`` (SQP only): ``auto`` runs the whole solve compiled when ``mpc.compile``
        is set and a C compiler works, else the Python SQP (``backend``/``backend_note`` say
        which and why); ``compiled`` requires the compiled solve (raises
        ``CompilationUnavailable``); ``python`` is the reference implementation.
        ``ipopt_options`` are passed to IPOPT (e.g. a tighter ``ipopt.tol`` for a reference).
        ``model_parameters``: the vehicle the MPC predicts with; default: the preset named by
        ``scenario.vehicle``."""
        if method not in ("sqp", "ipopt"):
            raise ValueError(f"method: unknown solver method {method!r} (sqp or ipopt)")
        if backend not in ("auto", "compiled", "python"):
            raise ValueError(f"backend: unknown SQP backend {backend!r} (auto, compiled, python)")
        self.scenario = scenario
        self.mpc = mpc
        self.method = method
        self.horizon = mpc.horizon
        self._ipopt_fallback = ipopt_fallback
        p = self.horizon
        self._n_u = INPUT_SIZE * p
        self._n_x = STATE_SIZE * p
        self._bound = np.array([mpc.torque_bound_nm, mpc.steering_bound_rad])
        self._lower = np.tile(-self._bound, p)
        self._upper = np.tile(self._bound, p)
        self._rate_bound = np.array(
            [
                mpc.torque_rate_bound_nm if mpc.torque_rate_bound_nm is not None else np.inf,
                mpc.steering_rate_bound_rad if mpc.steering_rate_bound_rad is not None else np.inf,
            ]
        )
        self._has_rate_bounds = bool(np.isfinite(self._rate_bound).any())
        if model_parameters is None:
            model_parameters = vehicle_model_parameters(scenario.vehicle)
        functions = _build_functions(scenario, mpc, model_parameters)
        self._compiled: CompiledSQP | None = None
        self.backend, self.backend_note = self._choose_backend(backend, model_parameters)
        if self._compiled is None:
            compiled = compile_functions(list(functions.values()), "empc_nmpc", enabled=mpc.compile)
            self._gauss_newton = NumericFunction(compiled["empc_gn_qp"])
            self._rollout = NumericFunction(compiled["empc_rollout"])
        self._difference = _difference_matrix(p)
        # Rate bounds: rows [D; -D] of C du <= d (only the components that have a bound).
        rate_limits = np.tile(self._rate_bound, self.horizon)
        self._rate_rows = np.isfinite(np.concatenate([rate_limits, rate_limits]))
        self._rate_constraints = np.vstack(
            [
                np.eye(self._n_u),
                -np.eye(self._n_u),
                np.vstack([self._difference, -self._difference])[self._rate_rows],
            ]
        )
        self._ipopt: ca.Function | None = None
        self._compiled_ipopt: CompiledIpopt | None = None
        self.ipopt_backend: Literal["casadi", "compiled"] = "casadi"  # of the IPOPT in use
        self._ipopt_max_iterations = mpc.max_iterations
        self._ipopt_functions = functions
        self._ipopt_options = dict(ipopt_options or {})
        self._previous: _Iterate | None = None
        self._active_set: np.ndarray | None = None

    # --- public -----------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget the previous plan (the next solve starts cold); call at episode start."""
        self._previous = None
        self._active_set = None
        if self._compiled is not None:
            self._compiled.reset()

    def solve(self, x0: np.ndarray, u_prev: np.ndarray, *, shift: int = 1) -> MPCSolution:
        """Solve from state ``x0``; ``u_prev`` is the input applied in the previous step.

        The warm start is the previous successful plan shifted by ``shift`` steps (the number of
        steps since it was computed), holding its last element; without one, the fixed cold guess
        (zero input, model rollout from ``x0``). Never raises on solver trouble: a failure comes
        back with ``success=False`` and the previous plan is kept for the next warm start.
        """
        if self._compiled is not None:
            return self._solve_compiled(x0, u_prev, shift)
        started = time.perf_counter()
        x0 = np.asarray(x0, dtype=float).reshape(STATE_SIZE)
        u_prev = np.asarray(u_prev, dtype=float).reshape(INPUT_SIZE)
        iterations = 0
        statuses: list[str] = []
        outcome: _SolveOutcome | None = None
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(u_prev))):
            statuses.append("non_finite_input")
        else:
            for attempt in self._attempts(x0, shift):
                outcome = attempt(x0, u_prev)
                if outcome is None:
                    continue
                iterations += outcome.iterations
                statuses.append(outcome.status)
                if outcome.converged:
                    break
        elapsed = time.perf_counter() - started
        if outcome is None or not outcome.converged:
            return self._failure(x0, ";".join(statuses) or "no_start", iterations, elapsed, outcome)
        self._previous = outcome.iterate
        self._active_set = outcome.active_set
        return self._success(x0, u_prev, outcome, statuses, iterations, elapsed)

    # --- the compiled solve -------------------------------------------------------------------

    def _choose_backend(
        self, requested: SQPBackend, model_parameters: VehicleParameters
    ) -> tuple[str, str]:
        """Build the compiled solver when asked for and possible: (backend, why)."""
        if self.method != "sqp":
            return "ipopt", "method is ipopt"
        if requested == "python":
            return "python", "requested"
        if not self.mpc.compile and requested == "auto":
            return "python", "mpc.compile is off"
        stage, track = stage_functions(
            self.scenario, self.mpc, model_parameters, prefix="empc_sqp", structured=True
        )
        data = ProblemData(
            bound=self._bound,
            rate_bound=self._rate_bound,
            q_initial=self.mpc.q_tracking,
            tracking_weights=np.array(_tracking_weights(self.mpc), dtype=float),
            input_weights=np.tile([self.mpc.q_torque, self.mpc.q_steering], self.horizon),
        )
        try:
            self._compiled = build_compiled_sqp(stage, track, self.horizon, _C_CONSTANTS, data)
        except CompilationUnavailable as error:
            if requested == "compiled":
                raise
            warnings.warn(
                f"the compiled SQP is unavailable ({error}); solving with the Python SQP",
                CompilationWarning,
                stacklevel=3,
            )
            return "python", f"compiled SQP unavailable: {error}"
        return "compiled", f"one C call per solve ({self._compiled.library.name})"

    def _solve_compiled(self, x0: Any, u_prev: Any, shift: int) -> MPCSolution:
        """``solve`` through one C call; IPOPT (in Python) only when both SQP attempts fail."""
        started = time.perf_counter()
        compiled = self._compiled
        assert compiled is not None
        code = compiled.run(x0, u_prev, max(int(shift), 0), self.mpc.max_iterations)
        if code == SOLVED and compiled._info[0] == 1:
            # The common case, kept lean: the warm (or only) attempt converged.
            return MPCSolution(
                U=compiled.plan.copy(),
                X=compiled.X.copy(),
                cost=compiled.cost,
                success=True,
                status="sqp_converged",
                iterations=int(compiled._info[2]),
                solve_time_s=time.perf_counter() - started,
            )
        x0 = compiled.x0.copy()
        u_prev = compiled.u_prev.copy()
        if code == NON_FINITE_INPUT:
            elapsed = time.perf_counter() - started
            return self._failure(x0, "non_finite_input", 0, elapsed, None)
        attempts = compiled.attempts()
        statuses = [status for status, _ in attempts]
        iterations = sum(count for _, count in attempts)
        if code == SOLVED:
            return MPCSolution(
                U=compiled.plan.copy(),
                X=compiled.X.copy(),
                cost=compiled.cost,
                success=True,
                status="recovered:" + ";".join(statuses),
                iterations=iterations,
                solve_time_s=time.perf_counter() - started,
            )
        outcome: _SolveOutcome | None = None
        if attempts:
            last = _Iterate(U=compiled.iterate_U.copy(), X=compiled.iterate_X.copy())
            outcome = _SolveOutcome(last, compiled.cost, False, statuses[-1], attempts[-1][1])
        if self._ipopt_fallback:
            start = self._warm_start(shift) or self._cold_start(x0)
            if start is not None:
                outcome = self._solve_ipopt(x0, u_prev, start)
                iterations += outcome.iterations
                statuses.append(outcome.status)
        elapsed = time.perf_counter() - started
        if outcome is None or not outcome.converged:
            return self._failure(x0, ";".join(statuses) or "no_start", iterations, elapsed, outcome)
        compiled.store_previous(outcome.iterate.U, outcome.iterate.X)
        return self._success(x0, u_prev, outcome, statuses, iterations, elapsed)

    def _success(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        outcome: Any,
        statuses: list[str],
        iterations: int,
        elapsed: float,
    ) -> MPCSolution:
        """The solution of a converged attempt (either solver path); ``statuses`` of every
        attempt, so that a solve that needed a second start says "recovered:"."""
        return MPCSolution(
            U=self._within_bounds(outcome.iterate.U.reshape(self.horizon, INPUT_SIZE), u_prev),
            X=np.vstack([x0, outcome.iterate.X.reshape(self.horizon, STATE_SIZE)]),
            cost=outcome.cost,
            success=True,
            status=statuses[0] if len(statuses) == 1 else "recovered:" + ";".join(statuses),
            iterations=iterations,
            solve_time_s=elapsed,
        )

    def _within_bounds(self, U: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The plan clipped exactly into the input (and rate) bounds.

        QP solvers meet bounds only to their tolerance (about 1e-8); clipping element by element,
        rate bound first, then box, makes every element exactly feasible (the intervals always
        intersect because the previous element lies in the box).
        """
        bounded = np.clip(U, -self._bound, self._bound)
        if self._has_rate_bounds:
            previous = np.clip(u_prev, -self._bound, self._bound)
            for k in range(self.horizon):
                step = np.clip(bounded[k], previous - self._rate_bound, previous + self._rate_bound)
                bounded[k] = np.clip(step, -self._bound, self._bound)
                previous = bounded[k]
        return bounded

    def _attempts(
        self, x0: np.ndarray, shift: int
    ) -> list[Callable[[np.ndarray, np.ndarray], _SolveOutcome | None]]:
        """Solvers to try in order: SQP warm, SQP cold, then IPOPT (reference or fallback)."""
        warm = self._warm_start(shift)

        def with_start(
            solver: Callable[[np.ndarray, np.ndarray, _Iterate], _SolveOutcome],
            start: _Iterate | None,
        ) -> Callable[[np.ndarray, np.ndarray], _SolveOutcome | None]:
            def run(x: np.ndarray, u: np.ndarray) -> _SolveOutcome | None:
                guess = start if start is not None else self._cold_start(x)
                return None if guess is None else solver(x, u, guess)

            return run

        attempts = []
        if self.method == "sqp":
            if warm is not None:
                attempts.append(with_start(self._solve_sqp, warm))
            attempts.append(with_start(self._solve_sqp, None))
        if self.method == "ipopt" or self._ipopt_fallback:
            attempts.append(with_start(self._solve_ipopt, warm))
        return attempts

    def rollout(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Predicted states (p+1, 6) of the MPC model from ``x0`` under the plan ``U`` (p, 2)."""
        X = self._rollout_states(np.asarray(x0, dtype=float), np.asarray(U, dtype=float))
        return np.vstack([x0, X.reshape(self.horizon, STATE_SIZE)])

    def _rollout_states(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """States x_1..x_p (6p,) of the MPC model (a fresh array)."""
        if self._compiled is not None:
            return self._compiled.rollout(x0, U)
        (X,) = self._rollout(x0, U.reshape(-1))
        return np.array(X, copy=True)

    # --- starts -----------------------------------------------------------------------------

    def _cold_start(self, x0: np.ndarray) -> _Iterate | None:
        U = np.zeros(self._n_u)
        X = self._rollout_states(x0, U)
        if not np.all(np.isfinite(X)):
            return None
        return _Iterate(U=U, X=X)

    def _warm_start(self, shift: int) -> _Iterate | None:
        previous = self._previous
        if self._compiled is not None and self._compiled.has_previous:
            previous = _Iterate(
                U=self._compiled.previous_U.copy(), X=self._compiled.previous_X.copy()
            )
        if previous is None:
            return None
        p = self.horizon
        U_rows = previous.U.reshape(p, INPUT_SIZE)
        X_rows = previous.X.reshape(p, STATE_SIZE)
        shift = max(int(shift), 0)
        keep_u = [min(i + shift, p - 1) for i in range(p)]
        keep_x = [min(i + shift, p - 1) for i in range(p)]
        return _Iterate(U=U_rows[keep_u].reshape(-1).copy(), X=X_rows[keep_x].reshape(-1).copy())

    # --- Gauss-Newton SQP ---------------------------------------------------------------------

    def _evaluate(self, x0: np.ndarray, it: _Iterate) -> _Linearisation:
        H, g, S, s, cost, defect, model_cost = self._gauss_newton(x0, it.X, it.U)
        return _Linearisation(
            H.copy(),
            g.copy(),
            S.copy(),
            s.copy(),
            float(cost[0]),
            float(defect[0]),
            float(model_cost[0]),
        )

    def _solve_qp(
        self, H: np.ndarray, g: np.ndarray, U: np.ndarray, u_prev: np.ndarray
    ) -> np.ndarray | None:
        """The SQP step du: box QP, or the general active-set QP when rate bounds are on."""
        lower = self._lower - U
        upper = self._upper - U
        if not self._has_rate_bounds:
            result = solve_box_qp(H, g, lower, upper, initial=self._qp_seed(U))
            return result.x if result.success else None
        rate = np.tile(self._rate_bound, self.horizon)
        offset = self._difference @ U
        offset[:INPUT_SIZE] -= u_prev
        limits = np.concatenate(
            [upper, -lower, np.concatenate([rate - offset, rate + offset])[self._rate_rows]]
        )
        # A feasible start: the current plan projected into the bounds, as a step.
        start = self._within_bounds(U.reshape(self.horizon, INPUT_SIZE), u_prev).reshape(-1) - U
        result = solve_inequality_qp(H, g, self._rate_constraints, limits, start)
        return result.x if result.success else None

    def _qp_seed(self, U: np.ndarray) -> np.ndarray | None:
        """Start the QP at the bounds active in the previous solve (active-set warm start)."""
        if self._active_set is None:
            return None
        seed = np.zeros(self._n_u)
        seed[self._active_set > 0] = (self._upper - U)[self._active_set > 0]
        seed[self._active_set < 0] = (self._lower - U)[self._active_set < 0]
        return seed

    def _solve_sqp(self, x0: np.ndarray, u_prev: np.ndarray, start: _Iterate) -> _SolveOutcome:
        """Gauss-Newton SQP with an l1 exact-penalty merit function and backtracking."""
        it = _Iterate(U=np.clip(start.U, self._lower, self._upper), X=start.X.copy())
        lin = self._evaluate(x0, it)
        scale = self._upper  # the bound of each input, for the scaled step test
        penalty = INITIAL_MERIT_PENALTY
        for iteration in range(1, self.mpc.max_iterations + 1):
            if not (lin.is_finite()):
                return _SolveOutcome(it, lin.cost, False, "sqp_non_finite", iteration)
            du = self._solve_qp(lin.H, lin.g, it.U, u_prev)
            if du is None:
                return _SolveOutcome(it, lin.cost, False, "sqp_qp_failed", iteration)
            dX = lin.S @ du + lin.s
            if (
                np.max(np.abs(du) / scale) < STEP_TOLERANCE
                and np.max(np.abs(dX)) < STATE_STEP_TOLERANCE_M
            ):
                U_new = np.clip(it.U + du, self._lower, self._upper)
                active = (U_new >= self._upper).astype(int) - (U_new <= self._lower).astype(int)
                converged = _Iterate(U=U_new, X=it.X + dX)
                return _SolveOutcome(converged, lin.cost, True, "sqp_converged", iteration, active)
            # Decrease of the cost predicted by the Gauss-Newton model of the full step; the
            # penalty grows until the merit function predicts a decrease (Nocedal & Wright 18.36).
            model_at_step = lin.model_cost + 2.0 * float(lin.g @ du) + float(du @ lin.H @ du)
            cost_decrease = lin.cost - model_at_step
            if lin.defect_l1 > 0.0 and cost_decrease < 0.0:
                needed = -cost_decrease / ((1.0 - PENALTY_DECREASE_SHARE) * lin.defect_l1)
                penalty = max(penalty, needed)
            predicted = max(cost_decrease + penalty * lin.defect_l1, 0.0)
            merit = lin.cost + penalty * lin.defect_l1
            step = 1.0
            for _ in range(MAX_BACKTRACKS):
                trial = _Iterate(U=it.U + step * du, X=it.X + step * dX)
                trial_lin = self._evaluate(x0, trial)
                trial_merit = trial_lin.cost + penalty * trial_lin.defect_l1
                if trial_merit <= merit - ARMIJO_FRACTION * step * predicted:  # False for NaN
                    break
                step *= 0.5
            else:
                return _SolveOutcome(it, lin.cost, False, "sqp_line_search_failed", iteration)
            it, lin = trial, trial_lin
        return _SolveOutcome(it, lin.cost, False, "sqp_max_iterations", self.mpc.max_iterations)

    # --- IPOPT (reference and fallback) ------------------------------------------------------

    def _ipopt_solver(self) -> ca.Function:
        """IPOPT: on compiled NLP functions once their library is built (``compiled_ipopt``:
        the same solves, faster), until then (and with ``mpc.compile`` off) uncompiled."""
        if self._ipopt is None or self._ipopt_max_iterations != self.mpc.max_iterations:
            self._ipopt = self._uncompiled_ipopt()
            self._ipopt_max_iterations = self.mpc.max_iterations
            self.ipopt_backend = "casadi"
            self._compiled_ipopt = (
                CompiledIpopt(
                    self._ipopt, ipopt_options(self.mpc.max_iterations, self._ipopt_options)
                )
                if self.mpc.compile
                else None
            )
        if self._compiled_ipopt is not None:
            compiled = self._compiled_ipopt.solver()
            if compiled is not None:
                self._ipopt, self._compiled_ipopt = compiled, None
                self.ipopt_backend = "compiled"
        return self._ipopt

    def _uncompiled_ipopt(self) -> ca.Function:
        return build_ipopt_solver(
            self._ipopt_functions,
            self.horizon,
            self._rate_bound,
            self.mpc.max_iterations,
            self._ipopt_options,
        )

    def compile_ipopt_now(self) -> Path | None:
        """Build the compiled IPOPT library in this process and wait for it (benchmarks, which
        must not time the uncompiled fallback while a builder runs); the next IPOPT solve uses
        it. Its path, or None without a compiler or when the build failed."""
        library = compile_now(self._uncompiled_ipopt())
        self._ipopt = None  # rebuilt at the next IPOPT solve, which then finds the library
        return library

    def _solve_ipopt(self, x0: np.ndarray, u_prev: np.ndarray, start: _Iterate) -> _SolveOutcome:
        solver = self._ipopt_solver()
        lbx, ubx, lbg, ubg = ipopt_bounds(self.horizon, self._lower, self._upper, self._rate_bound)
        w0 = np.concatenate([np.clip(start.U, self._lower, self._upper), start.X])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = solver(
                x0=w0, p=np.concatenate([x0, u_prev]), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg
            )
        stats = solver.stats()
        w = np.asarray(result["x"]).reshape(-1)
        it = _Iterate(U=np.clip(w[: self._n_u], self._lower, self._upper), X=w[self._n_u :].copy())
        cost = float(result["f"])
        converged = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
        status = f"ipopt_{stats.get('return_status', 'unknown')}"
        return _SolveOutcome(it, cost, converged, status, int(stats.get("iter_count", 0)))

    # --- failure ------------------------------------------------------------------------------

    def _failure(
        self,
        x0: np.ndarray,
        status: str,
        iterations: int,
        elapsed: float,
        outcome: _SolveOutcome | None,
    ) -> MPCSolution:
        """A failed solve: report the last iterate if it is finite, else zeros (never NaN)."""
        p = self.horizon
        U = np.zeros((p, INPUT_SIZE))
        X = np.tile(np.where(np.isfinite(x0), x0, 0.0), (p + 1, 1))
        cost = 0.0
        if (
            outcome is not None
            and np.all(np.isfinite(outcome.iterate.U))
            and np.all(np.isfinite(outcome.iterate.X))
        ):
            U = outcome.iterate.U.reshape(p, INPUT_SIZE).copy()
            X[1:] = outcome.iterate.X.reshape(p, STATE_SIZE)
            cost = outcome.cost if math.isfinite(outcome.cost) else 0.0
        return MPCSolution(
            U=U,
            X=X,
            cost=cost,
            success=False,
            status=status,
            iterations=iterations,
            solve_time_s=elapsed,
        )


# --- problem definition ---------------------------------------------------------------------


def _difference_matrix(horizon: int) -> np.ndarray:
    """D with (D U)_k = u_k - u_{k-1} for k >= 1 and (D U)_0 = u_0 (u_prev is subtracted apart)."""
    n = INPUT_SIZE * horizon
    D = np.eye(n)
    D[INPUT_SIZE:, :-INPUT_SIZE] -= np.eye(n - INPUT_SIZE)
    return D


def _tracking_weights(mpc: MPCConfig) -> list[float]:
    """Weight of e(x_k)^2 for k = 1..p: stage weight for x_1..x_{p-1}, terminal weight for x_p."""
    return [mpc.q_tracking] * (mpc.horizon - 1) + [mpc.terminal_weight]


def stage_functions(
    scenario: ScenarioConfig,
    mpc: MPCConfig,
    params: VehicleParameters,
    prefix: str = "empc",
    *,
    structured: bool = False,
) -> tuple[ca.Function, ca.Function]:
    """The model and cost pieces both SQP paths are built from (SX, dense outputs).

    ``<prefix>_stage(x, u) -> (x_next, dx_next/dx, dx_next/du)``: one RK4 step of the MPC model;
    ``<prefix>_track(x) -> (e, de/dx)``: the tracking error (m) and its gradient.

    The Jacobians come from CasADi's AD of the whole RK4 step, or (``structured``, the compiled
    solve) from the RK4 sensitivity recursion on the sparse Jacobian of the right-hand side
    followed by common-subexpression elimination: the same derivatives to rounding (tested),
    about a third fewer operations, and each RK4 stage's trigonometry of the steering angle
    (constant over the step) computed once instead of sixteen times.
    """
    rhs = vehicle_rhs_function(params, "mpc_rhs")
    x = ca.SX.sym("x", STATE_SIZE)
    u = ca.SX.sym("u", INPUT_SIZE)
    if structured:
        x_next, A, B = _rk4_with_sensitivities(rhs, x, u, scenario.dt_s, mpc.rk4_substeps)
        sizes = [STATE_SIZE, STATE_SIZE * STATE_SIZE, STATE_SIZE * INPUT_SIZE]
        joint = ca.cse(ca.vertcat(x_next, ca.vec(ca.densify(A)), ca.vec(ca.densify(B))))
        x_part, a_part, b_part = ca.vertsplit(joint, np.cumsum([0, *sizes]).tolist())
        outputs = [
            x_part,
            ca.reshape(a_part, STATE_SIZE, STATE_SIZE),
            ca.reshape(b_part, STATE_SIZE, INPUT_SIZE),
        ]
    else:
        x_next = rk4_step(rhs, x, u, scenario.dt_s, mpc.rk4_substeps)
        outputs = [x_next, ca.densify(ca.jacobian(x_next, x)), ca.densify(ca.jacobian(x_next, u))]
    stage = ca.Function(f"{prefix}_stage", [x, u], outputs)
    error = tracking_error(x, scenario)
    track = ca.Function(f"{prefix}_track", [x], [error, ca.densify(ca.jacobian(error, x))])
    return stage, track


def _rk4_with_sensitivities(
    rhs: ca.Function, x: ca.SX, u: ca.SX, duration_s: float, substeps: int
) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``vehicle.rk4_step`` (the same operations, so the same x_next) with its forward
    sensitivities d x_next / dx and d x_next / du propagated through every RK4 stage."""
    f = rhs(x, u)
    derivatives = ca.Function("rhs_jac", [x, u], [f, ca.jacobian(f, x), ca.jacobian(f, u)])
    h = duration_s / substeps
    state, S_x, S_u = x, ca.SX.eye(STATE_SIZE), ca.SX(STATE_SIZE, INPUT_SIZE)
    for _ in range(substeps):
        k1, A1, B1 = derivatives(state, u)
        d1_x, d1_u = ca.mtimes(A1, S_x), ca.mtimes(A1, S_u) + B1
        k2, A2, B2 = derivatives(state + 0.5 * h * k1, u)
        d2_x = ca.mtimes(A2, S_x + 0.5 * h * d1_x)
        d2_u = ca.mtimes(A2, S_u + 0.5 * h * d1_u) + B2
        k3, A3, B3 = derivatives(state + 0.5 * h * k2, u)
        d3_x = ca.mtimes(A3, S_x + 0.5 * h * d2_x)
        d3_u = ca.mtimes(A3, S_u + 0.5 * h * d2_u) + B3
        k4, A4, B4 = derivatives(state + h * k3, u)
        d4_x = ca.mtimes(A4, S_x + h * d3_x)
        d4_u = ca.mtimes(A4, S_u + h * d3_u) + B4
        state = state + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        S_x = S_x + (h / 6.0) * (d1_x + 2.0 * d2_x + 2.0 * d3_x + d4_x)
        S_u = S_u + (h / 6.0) * (d1_u + 2.0 * d2_u + 2.0 * d3_u + d4_u)
    return state, S_x, S_u


def _build_functions(
    scenario: ScenarioConfig, mpc: MPCConfig, params: VehicleParameters
) -> dict[str, ca.Function]:
    """The CasADi Functions of the problem: stage model, Gauss-Newton QP data, rollout, cost."""
    p = mpc.horizon
    n_u = INPUT_SIZE * p
    stage, track = stage_functions(scenario, mpc, params)

    input_weights = np.tile([mpc.q_torque, mpc.q_steering], p)
    tracking_weights = _tracking_weights(mpc)

    x0 = ca.MX.sym("x0", STATE_SIZE)
    X_vec = ca.MX.sym("X", STATE_SIZE * p)
    U_vec = ca.MX.sym("U", n_u)
    X = ca.reshape(X_vec, STATE_SIZE, p)
    U = ca.reshape(U_vec, INPUT_SIZE, p)

    sensitivity = ca.MX(STATE_SIZE, n_u)  # d(dx_k)/d(dU) of the linearised dynamics
    offset = ca.MX(STATE_SIZE, 1)  # dx_k at dU = 0 (driven by the shooting defects)
    sensitivities, offsets, residual_rows, jacobian_rows, defects = [], [], [], [], []
    error0, _ = track(x0)
    cost = mpc.q_tracking * error0**2
    for k in range(p):
        x_k = x0 if k == 0 else X[:, k - 1]
        predicted, A, B = stage(x_k, U[:, k])
        defect = predicted - X[:, k]
        placed_B = ca.horzcat(
            ca.MX(STATE_SIZE, INPUT_SIZE * k), B, ca.MX(STATE_SIZE, n_u - INPUT_SIZE * (k + 1))
        )
        sensitivity = ca.mtimes(A, sensitivity) + placed_B
        offset = ca.mtimes(A, offset) + defect
        sensitivities.append(sensitivity)
        offsets.append(offset)
        defects.append(defect)
        error_k, gradient_k = track(X[:, k])
        root = math.sqrt(tracking_weights[k])
        residual_rows.append(root * (error_k + ca.mtimes(gradient_k, offset)))
        jacobian_rows.append(root * ca.mtimes(gradient_k, sensitivity))
        cost = cost + tracking_weights[k] * error_k**2
    input_roots = np.sqrt(input_weights)
    residual = ca.vertcat(*residual_rows, input_roots * U_vec)
    jacobian = ca.vertcat(*jacobian_rows, ca.DM(np.diag(input_roots)))
    cost = cost + ca.sumsqr(input_roots * U_vec)
    defect_l1 = ca.sum1(ca.fabs(ca.vertcat(*defects)))
    gauss_newton = ca.Function(
        "empc_gn_qp",
        [x0, X_vec, U_vec],
        [
            ca.densify(ca.mtimes(jacobian.T, jacobian) + HESSIAN_REGULARISATION * ca.DM.eye(n_u)),
            ca.densify(ca.mtimes(jacobian.T, residual)),
            ca.densify(ca.vertcat(*sensitivities)),
            ca.densify(ca.vertcat(*offsets)),
            cost,
            defect_l1,
            mpc.q_tracking * error0**2 + ca.sumsqr(residual),
        ],
        ["x0", "X", "U"],
        ["H", "g", "S", "s", "cost", "defect_l1", "model_cost"],
    )

    states = []
    state = x0
    for k in range(p):
        state = stage(state, U[:, k])[0]
        states.append(state)
    rollout = ca.Function(
        "empc_rollout", [x0, U_vec], [ca.densify(ca.vertcat(*states))], ["x0", "U"], ["X"]
    )

    objective = ca.Function("empc_objective", [x0, X_vec, U_vec], [cost])
    shooting = ca.Function("empc_defects", [x0, X_vec, U_vec], [ca.densify(ca.vertcat(*defects))])
    return {
        "empc_gn_qp": gauss_newton,
        "empc_rollout": rollout,
        "empc_objective": objective,
        "empc_defects": shooting,
    }


def ipopt_bounds(
    horizon: int, lower: np.ndarray, upper: np.ndarray, rate_bound: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Variable and constraint bounds of the IPOPT formulation (w = [U, X])."""
    n_x = STATE_SIZE * horizon
    lbx = np.concatenate([lower, np.full(n_x, -np.inf)])
    ubx = np.concatenate([upper, np.full(n_x, np.inf)])
    lbg = np.zeros(n_x)
    ubg = np.zeros(n_x)
    if np.isfinite(rate_bound).any():
        rate = np.tile(rate_bound, horizon)
        lbg = np.concatenate([lbg, -rate])
        ubg = np.concatenate([ubg, rate])
    return lbx, ubx, lbg, ubg


def build_ipopt_solver(
    functions: dict[str, ca.Function],
    horizon: int,
    rate_bound: np.ndarray,
    max_iterations: int,
    extra_options: dict[str, Any] | None = None,
) -> ca.Function:
    """IPOPT on the same multiple-shooting problem: w = [U, X], parameters [x0, u_prev]."""
    n_u = INPUT_SIZE * horizon
    w = ca.MX.sym("w", n_u + STATE_SIZE * horizon)
    parameters = ca.MX.sym("p", STATE_SIZE + INPUT_SIZE)
    x0, u_prev = parameters[:STATE_SIZE], parameters[STATE_SIZE:]
    U_vec, X_vec = w[:n_u], w[n_u:]
    constraints = [functions["empc_defects"](x0, X_vec, U_vec)]
    if np.isfinite(rate_bound).any():
        D = ca.DM(_difference_matrix(horizon))
        difference = ca.mtimes(D, U_vec) - ca.vertcat(u_prev, ca.DM.zeros(n_u - INPUT_SIZE))
        constraints.append(difference)
    problem: dict[str, Any] = {
        "x": w,
        "p": parameters,
        "f": functions["empc_objective"](x0, X_vec, U_vec),
        "g": ca.vertcat(*constraints),
    }
    return ca.nlpsol("empc_ipopt", "ipopt", problem, ipopt_options(max_iterations, extra_options))


def ipopt_options(
    max_iterations: int, extra_options: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The nlpsol options of ``build_ipopt_solver`` (and of its compiled counterpart)."""
    options: dict[str, Any] = {
        "expand": True,
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": max_iterations,
        "error_on_fail": False,
        # NaN in a trial point (e.g. v_x -> 0) is handled by IPOPT's line search; don't print it.
        "show_eval_warnings": False,
    }
    options.update(extra_options or {})
    return options
