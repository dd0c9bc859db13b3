"""Small dense convex QPs of the SQP steps.

``solve_box_qp`` solves ``min 0.5 x'Hx + g'x  s.t.  lb <= x <= ub`` (the MPC's input bounds). It
first runs a primal-dual active-set method (Hintermueller, Ito and Kunisch 2002): each iteration
guesses the whole active set from the current primal and dual values and solves one linear system,
so several bounds change per iteration and two or three iterations are typical. That method is not
convergent for every positive definite H, so its answer is checked against the KKT conditions and,
when it fails, a primal active-set method (one bound added or released per iteration, finite
termination for positive definite H) finishes from there.

``solve_inequality_qp`` solves ``min 0.5 x'Hx + g'x  s.t.  C x <= d`` by a primal active-set method
from a feasible start; the MPC uses it when input-rate bounds are on.

``sqp_c/sqp.c`` holds a C copy of all three for the compiled NMPC solve, branch for branch (same
active-set decisions, tie-breaking and tolerances, read from this module's constants): change
them together; ``tests/empc/test_compiled_sqp.py`` compares the two on random QPs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgesv as _dgesv

MULTIPLIER_TOLERANCE = 1e-12
STEP_TOLERANCE = 1e-14


@dataclass(frozen=True)
class BoxQPResult:
    x: np.ndarray
    iterations: int
    success: bool


PDAS_MAX_ITERATIONS = 12
KKT_TOLERANCE = 1e-9  # relative to the problem's scale


def solve_box_qp(
    hessian: np.ndarray,
    gradient: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    initial: np.ndarray | None = None,
    max_iterations: int | None = None,
) -> BoxQPResult:
    """Solve the box QP; ``initial`` seeds the active set (warm start)."""
    fast = primal_dual_active_set(hessian, gradient, lower, upper, initial)
    if fast.success:
        return fast
    slow = primal_active_set(hessian, gradient, lower, upper, fast.x, max_iterations)
    return BoxQPResult(slow.x, fast.iterations + slow.iterations, slow.success)


def primal_dual_active_set(
    hessian: np.ndarray,
    gradient: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    initial: np.ndarray | None = None,
) -> BoxQPResult:
    """Primal-dual active-set iterations with diagonal scaling; ``success`` only at a KKT point.

    Written for speed on ~10 variables (it runs inside every SQP iteration): LAPACK is called
    directly and the active sets are compared as bytes.
    """
    n = gradient.shape[0]
    identity = _identity(n)
    diagonal = np.maximum(hessian.diagonal(), 1e-300)
    x = np.zeros(n) if initial is None else np.clip(initial, lower, upper)
    multiplier = hessian @ x + gradient
    previous_key = b""
    at_lower = at_upper = active = np.zeros(n, dtype=bool)
    iteration = 0
    for iteration in range(1, PDAS_MAX_ITERATIONS + 1):
        predictor = x - multiplier / diagonal
        at_lower = predictor < lower
        at_upper = predictor > upper
        key = at_lower.tobytes() + at_upper.tobytes()
        if key == previous_key:
            break
        previous_key = key
        active = at_lower | at_upper
        # Rows of fixed variables become x_i = bound; the others are the stationarity rows.
        matrix = hessian.copy()
        matrix[active] = identity[active]
        rhs = -gradient
        rhs[at_lower] = lower[at_lower]
        rhs[at_upper] = upper[at_upper]
        _, _, x, info = _dgesv(matrix, rhs)
        if info != 0:
            return BoxQPResult(np.clip(np.nan_to_num(x), lower, upper), iteration, False)
        multiplier = hessian @ x + gradient
        multiplier[~active] = 0.0
    tolerance = KKT_TOLERANCE * (1.0 + float(np.abs(gradient).max()))
    success = bool(
        np.isfinite(x).all()
        and (x >= lower - KKT_TOLERANCE * (1.0 + np.abs(lower))).all()
        and (x <= upper + KKT_TOLERANCE * (1.0 + np.abs(upper))).all()
        and (multiplier[at_lower] >= -tolerance).all()
        and (multiplier[at_upper] <= tolerance).all()
    )
    return BoxQPResult(np.clip(x, lower, upper), iteration, success)


_identities: dict[int, np.ndarray] = {}


def _identity(n: int) -> np.ndarray:
    if n not in _identities:
        _identities[n] = np.eye(n)
    return _identities[n]


def primal_active_set(
    hessian: np.ndarray,
    gradient: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    initial: np.ndarray | None = None,
    max_iterations: int | None = None,
) -> BoxQPResult:
    """Primal active-set method; ``initial`` (projected onto the box) seeds the working set."""
    n = gradient.shape[0]
    limit = max_iterations if max_iterations is not None else 4 * n + 10
    x = np.zeros(n) if initial is None else initial.astype(float, copy=True)
    np.clip(x, lower, upper, out=x)
    at_lower = x <= lower
    at_upper = (x >= upper) & ~at_lower
    for iteration in range(1, limit + 1):
        free = ~(at_lower | at_upper)
        residual = hessian @ x + gradient
        step = np.zeros(n)
        if free.any():
            try:
                step[free] = np.linalg.solve(hessian[np.ix_(free, free)], -residual[free])
            except np.linalg.LinAlgError:
                return BoxQPResult(x, iteration, False)
        if not np.all(np.isfinite(step)):
            return BoxQPResult(x, iteration, False)
        # Largest feasible fraction of the step along the free variables.
        fraction = 1.0
        blocking = -1
        blocking_at_upper = False
        with np.errstate(divide="ignore", invalid="ignore"):
            down = free & (step < -STEP_TOLERANCE)
            up = free & (step > STEP_TOLERANCE)
            if down.any():
                ratios = np.where(down, (lower - x) / step, np.inf)
                index = int(np.argmin(ratios))
                if ratios[index] < fraction:
                    fraction, blocking, blocking_at_upper = float(ratios[index]), index, False
            if up.any():
                ratios = np.where(up, (upper - x) / step, np.inf)
                index = int(np.argmin(ratios))
                if ratios[index] < fraction:
                    fraction, blocking, blocking_at_upper = float(ratios[index]), index, True
        x = x + max(fraction, 0.0) * step
        if blocking >= 0:
            # A bound blocks the step: add it to the working set and minimise again.
            if blocking_at_upper:
                x[blocking] = upper[blocking]
                at_upper[blocking] = True
            else:
                x[blocking] = lower[blocking]
                at_lower[blocking] = True
            continue
        # Subspace minimum reached: the multipliers of the fixed variables must have the right sign.
        multiplier = hessian @ x + gradient
        wrong_lower = at_lower & (multiplier < -MULTIPLIER_TOLERANCE)
        wrong_upper = at_upper & (multiplier > MULTIPLIER_TOLERANCE)
        violation = np.where(wrong_lower, -multiplier, 0.0) + np.where(wrong_upper, multiplier, 0.0)
        if not violation.any():
            return BoxQPResult(x, iteration, True)
        release = int(np.argmax(violation))
        at_lower[release] = False
        at_upper[release] = False
    return BoxQPResult(x, limit, False)


def solve_inequality_qp(
    hessian: np.ndarray,
    gradient: np.ndarray,
    constraints: np.ndarray,
    limits: np.ndarray,
    feasible_start: np.ndarray,
    max_iterations: int | None = None,
) -> BoxQPResult:
    """``min 0.5 x'Hx + g'x  s.t.  C x <= d`` by a primal active-set method (Nocedal & Wright 16.3).

    ``feasible_start`` must satisfy the constraints (the caller knows one: the projection of the
    current plan). The working set starts empty; a constraint that is a combination of the working
    set never blocks a step (the step lies in its null space), so the KKT matrix stays regular.
    """
    n = gradient.shape[0]
    limit = max_iterations if max_iterations is not None else 6 * n + 20
    x = feasible_start.astype(float, copy=True)
    working: list[int] = []
    scale = 1.0 + float(np.abs(gradient).max())
    for iteration in range(1, limit + 1):
        residual = hessian @ x + gradient
        m = len(working)
        kkt = np.zeros((n + m, n + m))
        kkt[:n, :n] = hessian
        if m:
            rows = constraints[working]
            kkt[:n, n:] = rows.T
            kkt[n:, :n] = rows
        rhs = np.concatenate([-residual, np.zeros(m)])
        _, _, solution, info = _dgesv(kkt, rhs)
        if info != 0 or not np.all(np.isfinite(solution)):
            return BoxQPResult(x, iteration, False)
        step, multipliers = solution[:n], solution[n:]
        slopes = constraints @ step
        slack = limits - constraints @ x
        fraction, blocking = 1.0, -1
        candidates = slopes > 1e-14
        candidates[working] = False
        if candidates.any():
            ratios = np.where(
                candidates, np.maximum(slack, 0.0) / np.where(candidates, slopes, 1.0), np.inf
            )
            index = int(np.argmin(ratios))
            if ratios[index] < 1.0:
                fraction, blocking = float(ratios[index]), index
        x = x + fraction * step
        if blocking >= 0:
            working.append(blocking)
            continue
        # Full step: x minimises over the working set, and the multipliers of this same KKT
        # solve belong to it. Optimal when none is negative, else drop the most negative.
        if m == 0 or multipliers.min() >= -KKT_TOLERANCE * scale:
            return BoxQPResult(x, iteration, True)
        working.pop(int(np.argmin(multipliers)))
    return BoxQPResult(x, limit, False)
