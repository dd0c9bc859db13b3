"""The compiled NMPC solve (one C call: worker/empc/sqp_c/sqp.c) against the Python reference.

The two implement the same algorithm branch for branch, so they agree far beyond the solver's own
tolerance: same status, same iteration counts, plans equal to about 1e-12 of the bounds.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from worker.config import RunConfig
from worker.config.paths import SinePath
from worker.empc import codegen
from worker.empc.compiled_sqp import CompiledSQP
from worker.empc.dense_qp import solve_box_qp, solve_inequality_qp
from worker.empc.mpc_problem import stage_functions
from worker.empc.nmpc import NMPC
from worker.empc.plant import Plant
from worker.empc.vehicle import MPC_MODEL_PARAMETERS

BOUNDS = np.array([50.0, 0.54105])  # |T_f| (N*m), |beta_f| (rad) of the default MPC
PLAN_TOLERANCE = 1e-9  # plan difference allowed, as a fraction of each input's bound


@pytest.fixture(scope="module")
def python_nmpc(default_config: RunConfig) -> NMPC:
    return NMPC(default_config.scenario, default_config.mpc, backend="python")


def _compiled(nmpc: NMPC) -> CompiledSQP:
    assert nmpc._compiled is not None
    return nmpc._compiled


def _episode_cost(config: RunConfig, nmpc: NMPC, x0: np.ndarray, steps: int) -> tuple[float, int]:
    """(E_mpc, solver failures) of a time-triggered closed loop (paper eq. 15)."""
    scenario, mpc = config.scenario, config.mpc
    plant = Plant(scenario.dt_s)
    nmpc.reset()
    x, u, total, failures = x0.copy(), np.zeros(2), 0.0, 0
    for _ in range(steps):
        solution = nmpc.solve(x, u)
        failures += not solution.success
        u = solution.U[0]
        x = plant.step(x, u)
        path = scenario.path
        assert isinstance(path, SinePath)
        error = x[2] - path.amplitude_m * np.sin(2 * np.pi * x[0] / path.period_m)
        stage = mpc.q_tracking * error**2 + mpc.q_torque * u[0] ** 2 + mpc.q_steering * u[1] ** 2
        total += stage * scenario.dt_s
    return total, failures


def test_compiled_solve_is_the_default_when_compiling(nmpc: NMPC) -> None:
    assert nmpc.backend == "compiled", nmpc.backend_note
    assert nmpc._compiled is not None and nmpc._compiled.library.exists()


def test_same_plans_as_the_python_solver_on_random_states(
    nmpc: NMPC, python_nmpc: NMPC, paper_x0: np.ndarray
) -> None:
    rng = np.random.default_rng(11)
    for trial in range(40):
        x0 = paper_x0 + rng.normal(0.0, [2.0, 1.5, 1.5, 0.2, 0.2, 0.1])
        u_prev = rng.uniform(-1.0, 1.0, 2) * BOUNDS
        if trial % 2 == 0:  # cold solves and warm ones (from a plan made at a nearby state)
            nmpc.reset()
            python_nmpc.reset()
        else:
            warm_from = x0 + rng.normal(0.0, 0.05, 6)
            assert nmpc.solve(warm_from, u_prev).success
            assert python_nmpc.solve(warm_from, u_prev).success
        ours, reference = nmpc.solve(x0, u_prev, shift=1), python_nmpc.solve(x0, u_prev, shift=1)
        assert ours.status == reference.status
        assert ours.success and ours.iterations == reference.iterations
        assert np.max(np.abs(ours.U - reference.U) / BOUNDS) < PLAN_TOLERANCE
        assert np.max(np.abs(ours.X - reference.X)) < 1e-8
        assert ours.cost == pytest.approx(reference.cost, rel=1e-10, abs=1e-12)


def test_closed_loop_cost_equals_python_and_ipopt(
    nmpc: NMPC, python_nmpc: NMPC, default_config: RunConfig, paper_x0: np.ndarray
) -> None:
    ipopt = NMPC(default_config.scenario, default_config.mpc, method="ipopt")
    steps = 30
    ours, ours_failures = _episode_cost(default_config, nmpc, paper_x0, steps)
    reference, _ = _episode_cost(default_config, python_nmpc, paper_x0, steps)
    by_ipopt, _ = _episode_cost(default_config, ipopt, paper_x0, steps)
    assert ours_failures == 0
    assert ours == pytest.approx(reference, rel=1e-10)
    assert ours == pytest.approx(by_ipopt, rel=1e-6)


def test_closed_loop_equals_tightly_converged_ipopt_on_a_near_perfect_episode(
    nmpc: NMPC, default_config: RunConfig
) -> None:
    # A randomised start whose episode tracks almost perfectly (E_mpc about 0.006): IPOPT with
    # its defaults differs there by about 1e-5 relative (it stops a little short of the optimum),
    # converged tightly it agrees with the SQP to far better than 1e-6.
    scenario = default_config.scenario
    rng = np.random.default_rng(2026)
    noise = np.asarray(scenario.initial_state_noise, dtype=float)
    starts = [np.asarray(scenario.initial_state) + rng.normal(0, 1, 6) * noise for _ in range(13)]
    tight = NMPC(
        scenario,
        default_config.mpc,
        method="ipopt",
        ipopt_options={"ipopt.tol": 1e-12, "ipopt.bound_relax_factor": 0.0},
    )
    ours, failures = _episode_cost(default_config, nmpc, starts[12], 40)
    reference, _ = _episode_cost(default_config, tight, starts[12], 40)
    assert failures == 0 and ours < 0.01
    assert ours == pytest.approx(reference, rel=1e-7)


def test_rate_bounds_and_terminal_weight_match_python(paper_x0: np.ndarray) -> None:
    config = RunConfig(
        algorithm="always",
        mpc={"torque_rate_bound_nm": 5.0, "steering_rate_bound_rad": 0.05, "terminal_weight": 2.0},
    )
    compiled = NMPC(config.scenario, config.mpc)
    reference = NMPC(config.scenario, config.mpc, backend="python")
    assert compiled.backend == "compiled"
    plant = Plant(config.scenario.dt_s)
    x, u = paper_x0.copy(), np.array([30.0, 0.2])
    for _ in range(10):
        ours, theirs = compiled.solve(x, u), reference.solve(x, u)
        assert ours.success and ours.status == theirs.status
        assert ours.iterations == theirs.iterations
        assert np.max(np.abs(ours.U - theirs.U) / BOUNDS) < PLAN_TOLERANCE
        steps = np.diff(np.vstack([u, ours.U]), axis=0)
        assert np.all(np.abs(steps) <= np.array([5.0, 0.05]) + 1e-12)  # to rounding of diff
        u = ours.U[0]
        x = plant.step(x, u)


def test_warm_start_shift_matches_python(
    nmpc: NMPC, python_nmpc: NMPC, paper_x0: np.ndarray
) -> None:
    plant = Plant(nmpc.scenario.dt_s)
    nmpc.reset()
    python_nmpc.reset()
    x, u = paper_x0.copy(), np.zeros(2)
    for step in range(12):
        shift = 1 + step % 3  # as the environment passes the steps since the last solve
        ours, theirs = nmpc.solve(x, u, shift=shift), python_nmpc.solve(x, u, shift=shift)
        assert ours.iterations == theirs.iterations
        assert np.max(np.abs(ours.U - theirs.U) / BOUNDS) < PLAN_TOLERANCE
        for _ in range(shift):
            u = ours.U[0]
            x = plant.step(x, u)


def test_failures_fall_back_to_ipopt_and_report_like_python(paper_x0: np.ndarray) -> None:
    config = RunConfig(algorithm="always", mpc={"max_iterations": 1})
    compiled = NMPC(config.scenario, config.mpc)
    reference = NMPC(config.scenario, config.mpc, backend="python")
    ours, theirs = compiled.solve(paper_x0, np.zeros(2)), reference.solve(paper_x0, np.zeros(2))
    assert not ours.success and ours.status == theirs.status
    assert "sqp_max_iterations" in ours.status and "ipopt" in ours.status
    assert np.allclose(ours.U, theirs.U, atol=1e-9) and np.isfinite(ours.cost)
    # Without the IPOPT fallback the last SQP iterate is reported, finite.
    alone = NMPC(config.scenario, config.mpc, ipopt_fallback=False)
    failed = alone.solve(paper_x0, np.zeros(2))
    assert failed.status == "sqp_max_iterations" and not failed.success
    assert np.all(np.isfinite(failed.U)) and np.all(np.isfinite(failed.X))


def test_ipopt_recovery_warm_starts_the_next_compiled_solve(
    default_config: RunConfig, paper_x0: np.ndarray, monkeypatch: pytest.MonkeyPatch
) -> None:
    compiled = NMPC(default_config.scenario, default_config.mpc)
    solver = _compiled(compiled)
    run = solver.run
    with monkeypatch.context() as patch:  # starve the SQP only; IPOPT keeps its iteration cap
        patch.setattr(solver, "run", lambda x0, u_prev, shift, _: run(x0, u_prev, shift, 1))
        recovered = compiled.solve(paper_x0, np.zeros(2))
    assert recovered.success, recovered.status
    assert recovered.status == "recovered:sqp_max_iterations;ipopt_Solve_Succeeded"
    assert solver.has_previous  # IPOPT's plan is the next warm start
    again = compiled.solve(paper_x0, np.zeros(2), shift=0)
    assert again.status == "sqp_converged" and again.iterations <= 2
    assert np.max(np.abs(again.U - recovered.U) / BOUNDS) < 1e-5


def test_non_finite_input_fails_cleanly(nmpc: NMPC, paper_x0: np.ndarray) -> None:
    bad = paper_x0.copy()
    bad[4] = np.inf
    solution = nmpc.solve(bad, np.zeros(2))
    assert not solution.success and solution.status == "non_finite_input"
    assert np.all(np.isfinite(solution.U)) and np.all(np.isfinite(solution.X))
    assert nmpc.solve(paper_x0, np.zeros(2)).success


def test_rollout_matches_the_python_rollout(
    nmpc: NMPC, python_nmpc: NMPC, paper_x0: np.ndarray
) -> None:
    U = np.array([[20.0, 0.1], [-10.0, -0.3], [0.0, 0.5], [50.0, 0.0], [-50.0, -0.54]])
    assert np.array_equal(nmpc.rollout(paper_x0, U), python_nmpc.rollout(paper_x0, U))


def test_structured_stage_sensitivities_equal_casadi_ad(
    default_config: RunConfig, paper_x0: np.ndarray
) -> None:
    scenario, mpc = default_config.scenario, default_config.mpc
    ad, _ = stage_functions(scenario, mpc, MPC_MODEL_PARAMETERS)
    structured, _ = stage_functions(scenario, mpc, MPC_MODEL_PARAMETERS, structured=True)
    assert structured.n_instructions() < 0.8 * ad.n_instructions()
    rng = np.random.default_rng(8)
    for _ in range(50):
        x = paper_x0 + rng.normal(0.0, [5.0, 3.0, 2.0, 0.5, 0.5, 0.3])
        u = rng.uniform(-1.0, 1.0, 2) * BOUNDS
        (x_ad, A_ad, B_ad), (x_st, A_st, B_st) = (
            [np.asarray(out) for out in function(x, u)] for function in (ad, structured)
        )
        assert np.array_equal(x_ad, x_st)  # the same RK4 operations
        assert np.allclose(A_ad, A_st, rtol=1e-12, atol=1e-13)
        assert np.allclose(B_ad, B_st, rtol=1e-12, atol=1e-13)


def _random_qp(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    factor = rng.normal(size=(n, n)) * rng.uniform(1e-3, 10.0, n)
    hessian = factor @ factor.T + 1e-6 * np.eye(n)
    return hessian, rng.normal(size=n) * 5, -rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 1.0, n)


def test_compiled_box_qp_matches_dense_qp(nmpc: NMPC) -> None:
    compiled = _compiled(nmpc)
    rng = np.random.default_rng(5)
    for trial in range(300):
        hessian, gradient, lower, upper = _random_qp(rng, 10)
        seed = None if trial % 3 == 0 else rng.uniform(lower, upper)
        x, ok = compiled.box_qp(hessian, gradient, lower, upper, seed)
        reference = solve_box_qp(hessian, gradient, lower, upper, initial=seed)
        assert ok == reference.success
        assert np.allclose(x, reference.x, atol=1e-9)


def test_compiled_inequality_qp_matches_dense_qp(nmpc: NMPC) -> None:
    compiled = _compiled(nmpc)
    rng = np.random.default_rng(6)
    difference = np.eye(10) - np.eye(10, k=-2)  # u_k - u_{k-1} rows, as the rate bounds
    rows = np.vstack([np.eye(10), -np.eye(10), difference, -difference])
    for _ in range(100):
        hessian, gradient, lower, upper = _random_qp(rng, 10)
        limits = np.concatenate([upper, -lower, np.full(20, 0.3)])
        x, ok = compiled.inequality_qp(hessian, gradient, rows, limits, np.zeros(10))
        reference = solve_inequality_qp(hessian, gradient, rows, limits, np.zeros(10))
        assert ok and reference.success
        assert np.allclose(x, reference.x, atol=1e-9)


def test_without_a_compiler_the_python_solver_is_used_and_said(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, default_config: RunConfig
) -> None:
    monkeypatch.setenv(codegen.CACHE_DIR_ENV, str(tmp_path))
    monkeypatch.setenv(codegen.COMPILER_ENV, "")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fallback = NMPC(default_config.scenario, default_config.mpc)
    assert fallback.backend == "python" and "no C compiler" in fallback.backend_note
    assert any(issubclass(w.category, codegen.CompilationWarning) for w in caught)
    assert fallback.solve(np.array(default_config.scenario.initial_state), np.zeros(2)).success
    with pytest.raises(codegen.CompilationUnavailable):
        NMPC(default_config.scenario, default_config.mpc, backend="compiled")
    off = default_config.mpc.model_copy(update={"compile": False})
    assert NMPC(default_config.scenario, off).backend == "python"


def test_library_is_cached_by_source_hash(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, default_config: RunConfig
) -> None:
    monkeypatch.setenv(codegen.CACHE_DIR_ENV, str(tmp_path))
    first = NMPC(default_config.scenario, default_config.mpc)
    library = _compiled(first).library
    built = library.stat().st_mtime_ns
    again = NMPC(default_config.scenario, default_config.mpc)
    assert _compiled(again).library == library and library.stat().st_mtime_ns == built
    other = default_config.mpc.model_copy(update={"rk4_substeps": 3})
    changed = NMPC(default_config.scenario, other)
    assert _compiled(changed).library != library
    # Weights and bounds are run-time data: they share the library.
    reweighted = default_config.mpc.model_copy(update={"q_steering": 0.01})
    assert _compiled(NMPC(default_config.scenario, reweighted)).library == library
    assert not list(tmp_path.rglob("empc-build-*"))
