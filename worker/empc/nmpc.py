"""Nonlinear MPC of the path-following task: ``NMPC(scenario, mpc).solve(x0, u_prev)``.

The problem (paper eqs. 6-8, reference-code cost and weights; multiple shooting over horizon p)
is formulated in ``worker.empc.mpc_problem``. ``NMPC`` builds it once (only x_0 and u_prev change
between solves) and chains its solver back ends: a Gauss-Newton SQP warm-started from the
previous plan shifted by the steps elapsed since it was computed, then from the cold guess, then
IPOPT on the same formulation (the reference with ``method="ipopt"``, and the fallback when both
SQP attempts fail).

Two implementations of the same SQP: with ``mpc.compile`` (the default) the whole solve is one
call into compiled C (``worker.empc.compiled_sqp``, ``sqp_c/sqp.c``: shift, iterations, QP, line
search, termination); without a compiler, or with ``backend="python"``, the Python loop of
``worker.empc.sqp_python`` calls one compiled CasADi function per linearisation and
``worker.empc.dense_qp`` for the QP. The Python loop is the reference the compiled one is tested
against (same statuses, iteration counts and plans to about 1e-12). ``NMPC.backend`` and
``NMPC.backend_note`` say which runs; IPOPT runs on compiled NLP functions once their library is
built (``worker.empc.compiled_ipopt``).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import casadi as ca
import numpy as np

from worker.config import MPCConfig, ScenarioConfig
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
from worker.empc.mpc_problem import (
    build_functions,
    build_ipopt_solver,
    ipopt_bounds,
    ipopt_options,
    stage_functions,
    tracking_weights,
    within_bounds,
)
from worker.empc.sqp_python import C_CONSTANTS, Iterate, PythonSQP, SolveOutcome
from worker.empc.vehicle import INPUT_SIZE, STATE_SIZE, VehicleParameters
from worker.empc.vehicle import model_parameters as vehicle_model_parameters

SolverMethod = Literal["sqp", "ipopt"]
SQPBackend = Literal["auto", "compiled", "python"]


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
        if model_parameters is None:
            model_parameters = vehicle_model_parameters(scenario.vehicle)
        functions = build_functions(scenario, mpc, model_parameters)
        self._compiled: CompiledSQP | None = None
        self._python_sqp: PythonSQP | None = None
        self.backend, self.backend_note = self._choose_backend(backend, model_parameters)
        if self._compiled is None:
            compiled = compile_functions(list(functions.values()), "empc_nmpc", enabled=mpc.compile)
            self._python_sqp = PythonSQP(
                NumericFunction(compiled["empc_gn_qp"]), p, self._bound, self._rate_bound
            )
            self._rollout = NumericFunction(compiled["empc_rollout"])
        self._ipopt: ca.Function | None = None
        self._compiled_ipopt: CompiledIpopt | None = None
        self.ipopt_backend: Literal["casadi", "compiled"] = "casadi"  # of the IPOPT in use
        self._ipopt_max_iterations = mpc.max_iterations
        self._ipopt_functions = functions
        self._ipopt_options = dict(ipopt_options or {})
        self._previous: Iterate | None = None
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
        outcome: SolveOutcome | None = None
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
            tracking_weights=np.array(tracking_weights(self.mpc), dtype=float),
            input_weights=np.tile([self.mpc.q_torque, self.mpc.q_steering], self.horizon),
        )
        try:
            self._compiled = build_compiled_sqp(stage, track, self.horizon, C_CONSTANTS, data)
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
        outcome: SolveOutcome | None = None
        if attempts:
            last = Iterate(U=compiled.iterate_U.copy(), X=compiled.iterate_X.copy())
            outcome = SolveOutcome(last, compiled.cost, False, statuses[-1], attempts[-1][1])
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
        """The plan clipped exactly into the input (and rate) bounds."""
        return within_bounds(U, u_prev, self._bound, self._rate_bound)

    def _attempts(
        self, x0: np.ndarray, shift: int
    ) -> list[Callable[[np.ndarray, np.ndarray], SolveOutcome | None]]:
        """Solvers to try in order: SQP warm, SQP cold, then IPOPT (reference or fallback)."""
        warm = self._warm_start(shift)

        def with_start(
            solver: Callable[[np.ndarray, np.ndarray, Iterate], SolveOutcome],
            start: Iterate | None,
        ) -> Callable[[np.ndarray, np.ndarray], SolveOutcome | None]:
            def run(x: np.ndarray, u: np.ndarray) -> SolveOutcome | None:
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

    def _cold_start(self, x0: np.ndarray) -> Iterate | None:
        U = np.zeros(self._n_u)
        X = self._rollout_states(x0, U)
        if not np.all(np.isfinite(X)):
            return None
        return Iterate(U=U, X=X)

    def _warm_start(self, shift: int) -> Iterate | None:
        previous = self._previous
        if self._compiled is not None and self._compiled.has_previous:
            previous = Iterate(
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
        return Iterate(U=U_rows[keep_u].reshape(-1).copy(), X=X_rows[keep_x].reshape(-1).copy())

    # --- the Python SQP ------------------------------------------------------------------------

    def _solve_sqp(self, x0: np.ndarray, u_prev: np.ndarray, start: Iterate) -> SolveOutcome:
        """One SQP attempt of the Python back end from ``start``."""
        assert self._python_sqp is not None
        return self._python_sqp.solve(x0, u_prev, start, self._active_set, self.mpc.max_iterations)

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

    def _solve_ipopt(self, x0: np.ndarray, u_prev: np.ndarray, start: Iterate) -> SolveOutcome:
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
        it = Iterate(U=np.clip(w[: self._n_u], self._lower, self._upper), X=w[self._n_u :].copy())
        cost = float(result["f"])
        converged = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
        status = f"ipopt_{stats.get('return_status', 'unknown')}"
        return SolveOutcome(it, cost, converged, status, int(stats.get("iter_count", 0)))

    # --- failure ------------------------------------------------------------------------------

    def _failure(
        self,
        x0: np.ndarray,
        status: str,
        iterations: int,
        elapsed: float,
        outcome: SolveOutcome | None,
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
