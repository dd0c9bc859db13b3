"""The NMPC problem of the path-following task (paper eqs. 6-8, reference-code cost and weights).

Multiple shooting, horizon p, RK4 with ``rk4_substeps`` sub-steps per dt::

    min  sum_{k=0}^{p-1} l(x_k, u_k)  +  w_T e(x_p)^2
    s.t. x_0 = x_hat,  x_{k+1} = F(x_k, u_k),  u_min <= u_k <= u_max,
         optional |u_k - u_{k-1}| <= Delta (u_{-1} = previously applied input)

with ``l`` the stage cost of ``worker.empc.cost`` and ``e`` the tracking error. The sum runs over
x_0..x_{p-1} as in the reference code (its controller library pairs x_k with u_k); the terminal
term is off by default (w_T = 0).

This module is the formulation: the CasADi Functions of the model, of the Gauss-Newton QP data
and of the objective and shooting defects, the bounds, and the same problem as an IPOPT NLP. The
solver back ends that use it: the compiled SQP (``worker.empc.compiled_sqp``, ``sqp_c/sqp.c``),
the Python SQP (``worker.empc.sqp_python``) and IPOPT (here, and compiled in
``worker.empc.compiled_ipopt``); ``worker.empc.nmpc.NMPC`` chooses and chains them.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from worker.config import MPCConfig, ScenarioConfig
from worker.empc.cost import tracking_error
from worker.empc.vehicle import (
    INPUT_SIZE,
    STATE_SIZE,
    VehicleParameters,
    rk4_step,
    vehicle_rhs_function,
)

HESSIAN_REGULARISATION = 1e-10  # keeps the QP strictly convex when an input weight is zero


def difference_matrix(horizon: int) -> np.ndarray:
    """D with (D U)_k = u_k - u_{k-1} for k >= 1 and (D U)_0 = u_0 (u_prev is subtracted apart)."""
    n = INPUT_SIZE * horizon
    D = np.eye(n)
    D[INPUT_SIZE:, :-INPUT_SIZE] -= np.eye(n - INPUT_SIZE)
    return D


def tracking_weights(mpc: MPCConfig) -> list[float]:
    """Weight of e(x_k)^2 for k = 1..p: stage weight for x_1..x_{p-1}, terminal weight for x_p."""
    return [mpc.q_tracking] * (mpc.horizon - 1) + [mpc.terminal_weight]


def within_bounds(
    U: np.ndarray, u_prev: np.ndarray, bound: np.ndarray, rate_bound: np.ndarray
) -> np.ndarray:
    """The plan ``U`` (p, 2) clipped exactly into the input bounds ``bound`` and the rate bounds
    ``rate_bound`` (inf = none) from the previously applied ``u_prev``.

    QP solvers meet bounds only to their tolerance (about 1e-8); clipping element by element,
    rate bound first, then box, makes every element exactly feasible (the intervals always
    intersect because the previous element lies in the box).
    """
    bounded = np.clip(U, -bound, bound)
    if np.isfinite(rate_bound).any():
        previous = np.clip(u_prev, -bound, bound)
        for k in range(U.shape[0]):
            step = np.clip(bounded[k], previous - rate_bound, previous + rate_bound)
            bounded[k] = np.clip(step, -bound, bound)
            previous = bounded[k]
    return bounded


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


def build_functions(
    scenario: ScenarioConfig, mpc: MPCConfig, params: VehicleParameters
) -> dict[str, ca.Function]:
    """The CasADi Functions of the problem: stage model, Gauss-Newton QP data, rollout, cost."""
    p = mpc.horizon
    n_u = INPUT_SIZE * p
    stage, track = stage_functions(scenario, mpc, params)

    input_weights = np.tile([mpc.q_torque, mpc.q_steering], p)
    weights = tracking_weights(mpc)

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
        root = math.sqrt(weights[k])
        residual_rows.append(root * (error_k + ca.mtimes(gradient_k, offset)))
        jacobian_rows.append(root * ca.mtimes(gradient_k, sensitivity))
        cost = cost + weights[k] * error_k**2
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
        D = ca.DM(difference_matrix(horizon))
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
