"""The NMPC: bounds, warm vs cold, agreement with IPOPT, failure handling, QP solvers."""

from __future__ import annotations

import numpy as np
import pytest

from worker.config import RunConfig
from worker.empc.dense_qp import primal_active_set, solve_box_qp, solve_inequality_qp
from worker.empc.nmpc import NMPC
from worker.empc.plant import Plant


def _closed_loop_states(
    nmpc: NMPC, x0: np.ndarray, steps: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(state, previous input) pairs along a time-triggered closed loop."""
    nmpc.reset()
    plant = Plant(nmpc.scenario.dt_s)
    x, u = x0.copy(), np.zeros(2)
    pairs = []
    for _ in range(steps):
        pairs.append((x.copy(), u.copy()))
        solution = nmpc.solve(x, u)
        assert solution.success, solution.status
        u = solution.U[0]
        x = plant.step(x, u)
    return pairs


def test_solution_shapes_and_every_plan_element_within_bounds(
    nmpc: NMPC, paper_x0: np.ndarray
) -> None:
    rng = np.random.default_rng(3)
    nmpc.reset()
    for _ in range(15):
        x0 = paper_x0 + rng.normal(0.0, [0.0, 1.0, 1.5, 0.2, 0.2, 0.1])
        solution = nmpc.solve(x0, np.zeros(2))
        assert solution.success, solution.status
        assert solution.U.shape == (5, 2) and solution.X.shape == (6, 6)
        assert np.array_equal(solution.X[0], x0)
        assert np.all(np.abs(solution.U[:, 0]) <= 50.0)
        assert np.all(np.abs(solution.U[:, 1]) <= 0.54105)
        assert solution.iterations >= 1 and solution.solve_time_s > 0
        # X is the model's prediction under U (multiple shooting converged: no defects left).
        assert np.max(np.abs(nmpc.rollout(x0, solution.U) - solution.X)) < 1e-6


def test_rate_bounds_hold_and_match_ipopt(paper_x0: np.ndarray) -> None:
    config = RunConfig(
        algorithm="always",
        mpc={"torque_rate_bound_nm": 5.0, "steering_rate_bound_rad": 0.05, "terminal_weight": 2.0},
    )
    sqp = NMPC(config.scenario, config.mpc)
    ipopt = NMPC(config.scenario, config.mpc, method="ipopt")
    plant = Plant(config.scenario.dt_s)
    x, u = paper_x0.copy(), np.array([30.0, 0.2])
    for _ in range(8):
        solution = sqp.solve(x, u)
        reference = ipopt.solve(x, u)
        assert solution.success and reference.success
        steps = np.diff(np.vstack([u, solution.U]), axis=0)
        assert np.all(np.abs(steps[:, 0]) <= 5.0 + 1e-12)
        assert np.all(np.abs(steps[:, 1]) <= 0.05 + 1e-12)
        assert np.all(np.abs(solution.U) <= [50.0, 0.54105])
        assert solution.cost == pytest.approx(reference.cost, rel=1e-3)
        u = solution.U[0]
        x = plant.step(x, u)


def test_warm_and_cold_solves_agree(nmpc: NMPC, paper_x0: np.ndarray) -> None:
    pairs = _closed_loop_states(nmpc, paper_x0, 12)
    for index in range(4, len(pairs)):
        x, u = pairs[index]
        # Warm: the plan made one step earlier, shifted by one step.
        nmpc.reset()
        assert nmpc.solve(*pairs[index - 1]).success
        warm = nmpc.solve(x, u, shift=1)
        nmpc.reset()
        cold = nmpc.solve(x, u)
        assert warm.success and cold.success
        assert np.max(np.abs(warm.U - cold.U) / [50.0, 0.54105]) < 1e-5
        assert warm.cost == pytest.approx(cold.cost, rel=1e-8, abs=1e-10)
        assert warm.iterations <= cold.iterations


def test_sqp_agrees_with_ipopt_on_the_same_problem(
    nmpc: NMPC, paper_x0: np.ndarray, default_config: RunConfig
) -> None:
    ipopt = NMPC(default_config.scenario, default_config.mpc, method="ipopt")
    for x, u in _closed_loop_states(nmpc, paper_x0, 10)[::3]:
        nmpc.reset()
        ours, reference = nmpc.solve(x, u), ipopt.solve(x, u)
        assert ours.success and reference.success, (ours.status, reference.status)
        assert ours.cost <= reference.cost * (1 + 1e-6) + 1e-9
        assert ours.cost == pytest.approx(reference.cost, rel=1e-5)


def test_injected_failure_returns_finite_unsuccessful_solution(paper_x0: np.ndarray) -> None:
    config = RunConfig(algorithm="always", mpc={"max_iterations": 1})
    starved = NMPC(config.scenario, config.mpc)
    solution = starved.solve(paper_x0, np.zeros(2))
    assert not solution.success
    assert "sqp_max_iterations" in solution.status and "ipopt" in solution.status
    assert np.all(np.isfinite(solution.U)) and np.all(np.isfinite(solution.X))
    assert np.isfinite(solution.cost)


def test_non_finite_state_fails_cleanly(nmpc: NMPC, paper_x0: np.ndarray) -> None:
    bad = paper_x0.copy()
    bad[1] = np.nan
    solution = nmpc.solve(bad, np.zeros(2))
    assert not solution.success and solution.status == "non_finite_input"
    assert np.all(np.isfinite(solution.U)) and np.all(np.isfinite(solution.X))
    # The failure did not poison the solver: the next solve from a good state works.
    assert nmpc.solve(paper_x0, np.zeros(2)).success


def test_unknown_method_is_rejected(default_config: RunConfig) -> None:
    with pytest.raises(ValueError, match="method"):
        NMPC(default_config.scenario, default_config.mpc, method="newton")  # type: ignore[arg-type]


def _random_qp(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    factor = rng.normal(size=(n, n)) * rng.uniform(1e-3, 10.0, n)
    hessian = factor @ factor.T + 1e-6 * np.eye(n)
    return hessian, rng.normal(size=n) * 5, -rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 1.0, n)


def test_box_qp_solution_satisfies_kkt_conditions() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        hessian, gradient, lower, upper = _random_qp(rng, 10)
        result = solve_box_qp(hessian, gradient, lower, upper)
        assert result.success
        x, residual = result.x, hessian @ result.x + gradient
        assert np.all(x >= lower) and np.all(x <= upper)
        free = (x > lower + 1e-9) & (x < upper - 1e-9)
        assert np.all(np.abs(residual[free]) < 1e-7 * (1 + np.abs(gradient).max()))
        assert np.all(residual[x <= lower + 1e-9] >= -1e-7)
        assert np.all(residual[x >= upper - 1e-9] <= 1e-7)
        assert np.allclose(x, primal_active_set(hessian, gradient, lower, upper).x, atol=1e-9)


def test_inequality_qp_matches_box_qp_on_box_constraints() -> None:
    rng = np.random.default_rng(1)
    for _ in range(100):
        hessian, gradient, lower, upper = _random_qp(rng, 6)
        rows = np.vstack([np.eye(6), -np.eye(6)])
        general = solve_inequality_qp(
            hessian, gradient, rows, np.concatenate([upper, -lower]), np.zeros(6)
        )
        assert general.success
        assert np.allclose(general.x, solve_box_qp(hessian, gradient, lower, upper).x, atol=1e-8)
