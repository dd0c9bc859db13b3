"""The Gauss-Newton SQP in Python: the NMPC's reference back end.

At the current iterate (x_1..x_p, u_0..u_{p-1}) the stage linearisations are condensed onto the
input steps (10 variables; ``mpc_problem.build_functions``' ``empc_gn_qp``, one compiled CasADi
call); the box-constrained QP is solved by a primal-dual active-set method (finished by a
primal active set when it does not converge), or with rate bounds by a primal active-set method
for general inequalities (``worker.empc.dense_qp``), followed by a backtracking line search on an
l1 exact-penalty merit function. The compiled back end (``worker.empc.compiled_sqp``,
``sqp_c/sqp.c``) mirrors this loop branch for branch and reads the constants below (one
definition each, written into its generated source); it is tested against this one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from worker.empc import dense_qp
from worker.empc.codegen import NumericFunction
from worker.empc.dense_qp import solve_box_qp, solve_inequality_qp
from worker.empc.mpc_problem import HESSIAN_REGULARISATION, difference_matrix, within_bounds
from worker.empc.vehicle import INPUT_SIZE

STEP_TOLERANCE = 1e-7  # converged when every input step is below this fraction of its bound ...
STATE_STEP_TOLERANCE_M = 1e-7  # ... and every state correction below this (SI units)
INITIAL_MERIT_PENALTY = 1.0  # initial weight of the shooting defects' l1 norm in the merit function
PENALTY_DECREASE_SHARE = 0.5  # the penalty grows so that defects give this share of the decrease
ARMIJO_FRACTION = 1e-4
MAX_BACKTRACKS = 12

# The constants of the algorithm as the compiled solve (sqp_c/sqp.c) reads them: one definition
# each, here, in mpc_problem and in dense_qp, written into the generated C source (and so into
# its cache key).
C_CONSTANTS: dict[str, float] = {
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


@dataclass
class Iterate:
    U: np.ndarray  # (2p,) inputs, u_k at [2k:2k+2]
    X: np.ndarray  # (6p,) states x_1..x_p, x_{k+1} at [6k:6k+6]


class Linearisation(NamedTuple):
    """The Gauss-Newton QP data at one iterate (see ``mpc_problem.build_functions``)."""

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
class SolveOutcome:
    iterate: Iterate
    cost: float
    converged: bool
    status: str
    iterations: int
    active_set: np.ndarray | None = field(default=None)


class PythonSQP:
    """One problem's Python SQP: ``solve(x0, u_prev, start, active_set, max_iterations)``."""

    def __init__(
        self,
        gauss_newton: NumericFunction,
        horizon: int,
        bound: np.ndarray,
        rate_bound: np.ndarray,
    ) -> None:
        self._gauss_newton = gauss_newton
        self.horizon = horizon
        self._n_u = INPUT_SIZE * horizon
        self._bound = bound
        self._rate_bound = rate_bound
        self._lower = np.tile(-bound, horizon)
        self._upper = np.tile(bound, horizon)
        self._has_rate_bounds = bool(np.isfinite(rate_bound).any())
        self._difference = difference_matrix(horizon)
        # Rate bounds: rows [D; -D] of C du <= d (only the components that have a bound).
        rate_limits = np.tile(rate_bound, horizon)
        self._rate_rows = np.isfinite(np.concatenate([rate_limits, rate_limits]))
        self._rate_constraints = np.vstack(
            [
                np.eye(self._n_u),
                -np.eye(self._n_u),
                np.vstack([self._difference, -self._difference])[self._rate_rows],
            ]
        )

    def evaluate(self, x0: np.ndarray, it: Iterate) -> Linearisation:
        H, g, S, s, cost, defect, model_cost = self._gauss_newton(x0, it.X, it.U)
        return Linearisation(
            H.copy(),
            g.copy(),
            S.copy(),
            s.copy(),
            float(cost[0]),
            float(defect[0]),
            float(model_cost[0]),
        )

    def solve_qp(
        self,
        H: np.ndarray,
        g: np.ndarray,
        U: np.ndarray,
        u_prev: np.ndarray,
        active_set: np.ndarray | None,
    ) -> np.ndarray | None:
        """The SQP step du: box QP, or the general active-set QP when rate bounds are on."""
        lower = self._lower - U
        upper = self._upper - U
        if not self._has_rate_bounds:
            result = solve_box_qp(H, g, lower, upper, initial=self._qp_seed(U, active_set))
            return result.x if result.success else None
        rate = np.tile(self._rate_bound, self.horizon)
        offset = self._difference @ U
        offset[:INPUT_SIZE] -= u_prev
        limits = np.concatenate(
            [upper, -lower, np.concatenate([rate - offset, rate + offset])[self._rate_rows]]
        )
        # A feasible start: the current plan projected into the bounds, as a step.
        bounded = within_bounds(
            U.reshape(self.horizon, INPUT_SIZE), u_prev, self._bound, self._rate_bound
        )
        start = bounded.reshape(-1) - U
        result = solve_inequality_qp(H, g, self._rate_constraints, limits, start)
        return result.x if result.success else None

    def _qp_seed(self, U: np.ndarray, active_set: np.ndarray | None) -> np.ndarray | None:
        """Start the QP at the bounds active in the previous solve (active-set warm start)."""
        if active_set is None:
            return None
        seed = np.zeros(self._n_u)
        seed[active_set > 0] = (self._upper - U)[active_set > 0]
        seed[active_set < 0] = (self._lower - U)[active_set < 0]
        return seed

    def solve(
        self,
        x0: np.ndarray,
        u_prev: np.ndarray,
        start: Iterate,
        active_set: np.ndarray | None,
        max_iterations: int,
    ) -> SolveOutcome:
        """Gauss-Newton SQP with an l1 exact-penalty merit function and backtracking, from
        ``start``; ``active_set``: the bounds active in the previous solve (QP warm start)."""
        it = Iterate(U=np.clip(start.U, self._lower, self._upper), X=start.X.copy())
        lin = self.evaluate(x0, it)
        scale = self._upper  # the bound of each input, for the scaled step test
        penalty = INITIAL_MERIT_PENALTY
        for iteration in range(1, max_iterations + 1):
            if not (lin.is_finite()):
                return SolveOutcome(it, lin.cost, False, "sqp_non_finite", iteration)
            du = self.solve_qp(lin.H, lin.g, it.U, u_prev, active_set)
            if du is None:
                return SolveOutcome(it, lin.cost, False, "sqp_qp_failed", iteration)
            dX = lin.S @ du + lin.s
            if (
                np.max(np.abs(du) / scale) < STEP_TOLERANCE
                and np.max(np.abs(dX)) < STATE_STEP_TOLERANCE_M
            ):
                U_new = np.clip(it.U + du, self._lower, self._upper)
                active = (U_new >= self._upper).astype(int) - (U_new <= self._lower).astype(int)
                converged = Iterate(U=U_new, X=it.X + dX)
                return SolveOutcome(converged, lin.cost, True, "sqp_converged", iteration, active)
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
                trial = Iterate(U=it.U + step * du, X=it.X + step * dX)
                trial_lin = self.evaluate(x0, trial)
                trial_merit = trial_lin.cost + penalty * trial_lin.defect_l1
                if trial_merit <= merit - ARMIJO_FRACTION * step * predicted:  # False for NaN
                    break
                step *= 0.5
            else:
                return SolveOutcome(it, lin.cost, False, "sqp_line_search_failed", iteration)
            it, lin = trial, trial_lin
        return SolveOutcome(it, lin.cost, False, "sqp_max_iterations", max_iterations)
