"""The environment's fast step path (issue #18) changes no result, bit for bit.

``_ReferenceEnv`` keeps the step logic as it was before the fast path, verbatim: one compiled
closed-loop function (plant, model prediction, cost, checks, evaluated at every step), the
observation written into a float32 array and clipped, the info dict built from the arrays. Both
envs run the same fixed action sequences from the same seeded starts, and every observation,
reward, flag and info entry must be identical: same type, same value, same bits.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np
import pytest

from worker.config import RunConfig
from worker.config.paths import SinePath
from worker.empc.codegen import NumericFunction, compile_functions
from worker.empc.cost import stage_cost, tracking_error
from worker.empc.env import (
    _TWO_PI,
    FEATURE_HEADING_ERROR_RAD,
    FEATURE_LATERAL_ERROR_M,
    FEATURE_PLAN_HEADING_RAD,
    FEATURE_PLAN_LATERAL_M,
    FEATURE_V_X_MPS,
    FEATURE_V_Y_MPS,
    FEATURE_YAW_RATE_RADPS,
    OBSERVATION_LIMIT,
    SOLVER_STATUS_FAILED,
    SOLVER_STATUS_NO_SOLVE,
    SOLVER_STATUS_SOLVED,
    EventTriggeredMPCEnv,
)
from worker.empc.plant import PLANT_RK4_SUBSTEPS, plant_step_expression
from worker.empc.vehicle import (
    INPUT_SIZE,
    L_X,
    L_Y,
    MPC_MODEL_PARAMETERS,
    PLANT_PARAMETERS,
    PSI,
    STATE_SIZE,
    STEERING,
    TORQUE,
    V_X,
    V_Y,
    YAW_RATE,
    rk4_step,
    vehicle_rhs_function,
)


def _reference_closed_loop_step_function(config: RunConfig) -> ca.Function:
    scenario, mpc = config.scenario, config.mpc
    x = ca.SX.sym("x", STATE_SIZE)
    u = ca.SX.sym("u", INPUT_SIZE)
    x_bar = ca.SX.sym("x_bar", STATE_SIZE)
    x_next = plant_step_expression(x, u, scenario.dt_s, PLANT_PARAMETERS, PLANT_RK4_SUBSTEPS)
    model = vehicle_rhs_function(MPC_MODEL_PARAMETERS, "model_rhs")
    x_bar_next = rk4_step(model, x_bar, u, scenario.dt_s, mpc.rk4_substeps)
    cost = stage_cost(x_next, u, scenario, mpc)
    error = tracking_error(x_next, scenario)
    return ca.Function(
        "empc_closed_loop_step",
        [x, u, x_bar],
        [x_next, x_bar_next, cost, error, ca.sum1(x_next) + cost + error, ca.sum1(x_bar_next)],
        ["x", "u", "x_bar"],
        ["x_next", "x_bar_next", "stage_cost", "tracking_error", "plant_check", "model_check"],
    )


class _ReferenceEnv(EventTriggeredMPCEnv):
    """The env's step, reset, observations and info as before the fast path (kept verbatim)."""

    def __init__(self, config: RunConfig, **kwargs: Any) -> None:
        super().__init__(config, **kwargs)
        function = _reference_closed_loop_step_function(self.config)
        # The module name of the code before the fast path: its cached library is reused.
        compiled = compile_functions([function], "empc_env", enabled=self.mpc_config.compile)
        self._reference_step = NumericFunction(compiled[function.name()])
        kind = self.config.observation.kind
        self._reference_observation = (
            self._reference_feature_observation
            if kind == "features"
            else self._reference_paper_observation
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super(EventTriggeredMPCEnv, self).reset(seed=seed)
        options = options or {}
        x0 = self._initial_state.copy()
        if options.get("initial_state") is not None:
            x0 = np.asarray(options["initial_state"], dtype=float).reshape(-1)
        if options.get("randomize"):
            x0 = x0 + self.np_random.normal(0.0, 1.0, STATE_SIZE) * self._noise
        elif self._train_noise is not None and options.get("initial_state") is None:
            x0 = x0 + self.np_random.normal(0.0, 1.0, STATE_SIZE) * self._train_noise
        self._reference_reset_state(x0)
        return self._reference_observation(), self._reference_info(
            action=0,
            requested=0,
            forced=False,
            guard_forced=False,
            status=SOLVER_STATUS_NO_SOLVE,
            solve_time_s=0.0,
            stage_cost=0.0,
            iterations=0,
            status_text="",
        )

    def step(self, action: int | np.int64) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        requested = int(action)
        if requested not in (0, 1):
            raise ValueError(f"action: must be 0 or 1, got {action!r}")
        forced = self._step_index == 0
        executed = 1 if forced else requested
        guard_forced = False
        if self._guard_enabled and not executed:
            guard_forced = self._guard_fires()
            executed = int(guard_forced)
        status, solve_time_s, iterations, status_text = SOLVER_STATUS_NO_SOLVE, 0.0, 0, ""
        if executed:
            solution = self.nmpc.solve(self._x, self._u_prev, shift=self._steps_since_event)
            solve_time_s = solution.solve_time_s if self.record_solve_time else 0.0
            iterations, status_text = solution.iterations, solution.status
            self.mpc_solves += 1
            self.mpc_time_s += solve_time_s
            if solution.success:
                self._plan_U, self._plan_X = solution.U, solution.X
                self._steps_since_event = 0
                status = SOLVER_STATUS_SOLVED
            else:
                self.solver_failures += 1
                status = SOLVER_STATUS_FAILED
        plan_index = min(self._steps_since_event, self.horizon - 1)
        u = self._plan_U[plan_index]
        x_next, x_bar_model, cost, error, plant_check, model_check = self._reference_step(
            self._x, u, self._x_bar
        )
        self._steps_since_event += 1
        within_plan = self._steps_since_event <= self.horizon
        stage = float(cost[0])
        terminated = False
        reward = -stage * self.dt_s - self.rho_c * executed
        rolled_forward = not within_plan and self._roll_stale_prediction
        if not (
            math.isfinite(plant_check[0]) and (not rolled_forward or math.isfinite(model_check[0]))
        ):
            stage = self.mpc_config.q_tracking * self.scenario.divergence_threshold_m2
            reward = -stage * self.dt_s - self.rho_c * executed - self.scenario.divergence_penalty
            terminated = True
        else:
            self._x = x_next.copy()
            if within_plan:
                self._x_bar = self._plan_X[self._steps_since_event]
            elif rolled_forward:
                self._x_bar = x_bar_model.copy()
            else:
                self._x_bar = self._plan_X[self.horizon]
            self._error = float(error[0])
            if self._error**2 > self.scenario.divergence_threshold_m2:
                reward -= self.scenario.divergence_penalty
                terminated = True
        self._u_prev = u
        self._step_index += 1
        truncated = not terminated and self._step_index >= self.steps_per_episode
        self._done = terminated or truncated
        info = self._reference_info(
            action=executed,
            requested=requested,
            forced=forced,
            guard_forced=guard_forced,
            status=status,
            solve_time_s=solve_time_s,
            stage_cost=stage,
            iterations=iterations,
            status_text=status_text,
        )
        info["terminated_by_divergence"] = terminated
        if self._reward_scale != 1.0:
            info["unscaled_reward"] = float(reward)
            reward *= self._reward_scale
        return self._reference_observation(), float(reward), terminated, truncated, info

    def _guard_fires(self) -> bool:
        max_steps = self._guard_max_steps
        if max_steps is not None and self._steps_since_event >= max_steps:
            return True
        max_error = self._guard_max_error
        return max_error is not None and abs(self._error) >= max_error

    def _reference_reset_state(self, x0: np.ndarray) -> None:
        self.nmpc.reset()
        self._x = np.asarray(x0, dtype=float).copy()
        self._u_prev = np.zeros(INPUT_SIZE)
        self._plan_U = np.zeros((self.horizon, INPUT_SIZE))
        self._plan_X = self.nmpc.rollout(self._x, self._plan_U)
        self._x_bar = self._x.copy()
        path = self.scenario.path
        assert isinstance(path, SinePath)
        self._error = float(
            self._x[L_Y]
            - path.amplitude_m * math.sin(2.0 * math.pi * float(self._x[L_X]) / path.period_m)
        )
        self._steps_since_event = 0
        self._step_index = 0
        self._done = False
        self.mpc_solves = 0
        self.mpc_time_s = 0.0
        self.solver_failures = 0

    def _reference_paper_observation(self) -> np.ndarray:
        observation = np.empty(self._observation_size, dtype=np.float32)
        observation[:STATE_SIZE] = self._x
        observation[STATE_SIZE : 2 * STATE_SIZE] = self._x_bar
        if self._observe_steps_since_event:
            observation[2 * STATE_SIZE] = self._steps_since_event
        np.minimum(observation, OBSERVATION_LIMIT, out=observation)
        np.maximum(observation, -OBSERVATION_LIMIT, out=observation)
        return observation

    def _reference_feature_observation(self) -> np.ndarray:
        x, x_bar = self._x.tolist(), self._x_bar.tolist()
        amplitude, wavenumber = self._path_amplitude, self._path_wavenumber
        phase = wavenumber * x[L_X]
        cos_phase = math.cos(phase)
        psi = x[PSI]
        path_heading = math.atan(amplitude * wavenumber * cos_phase)
        bar_error = x_bar[L_Y] - amplitude * math.sin(wavenumber * x_bar[L_X])
        k = self._steps_since_event
        p = self.horizon
        observation = np.array(
            (
                math.sin(phase),
                cos_phase,
                self._error / FEATURE_LATERAL_ERROR_M,
                math.remainder(psi - path_heading, _TWO_PI) / FEATURE_HEADING_ERROR_RAD,
                x[V_X] / FEATURE_V_X_MPS,
                x[V_Y] / FEATURE_V_Y_MPS,
                x[YAW_RATE] / FEATURE_YAW_RATE_RADPS,
                (self._error - bar_error) / FEATURE_PLAN_LATERAL_M,
                math.remainder(psi - x_bar[PSI], _TWO_PI) / FEATURE_PLAN_HEADING_RAD,
                k / p,
                max(0, p - k) / p,
            ),
            dtype=np.float32,
        )
        np.minimum(observation, OBSERVATION_LIMIT, out=observation)
        np.maximum(observation, -OBSERVATION_LIMIT, out=observation)
        return observation

    def _reference_info(
        self,
        *,
        action: int,
        requested: int,
        forced: bool,
        guard_forced: bool,
        status: int,
        solve_time_s: float,
        stage_cost: float,
        iterations: int,
        status_text: str,
    ) -> dict[str, Any]:
        state = self._x.tolist()
        l_x, l_y = state[L_X], state[L_Y]
        applied = self._u_prev.tolist()
        torque, steering = applied[TORQUE], applied[STEERING]
        return {
            "t": self._step_index * self.dt_s,
            "l_x": l_x,
            "l_y": l_y,
            "l_y_ref": l_y - self._error,
            "tracking_error": self._error,
            "a": action,
            "T_f": torque,
            "beta_f": steering,
            "stage_cost": stage_cost,
            "solver_status": status,
            "solve_time_s": solve_time_s,
            "steps_since_event": self._steps_since_event,
            "forced": 1 if guard_forced else 0,
            "solver_failed": status == SOLVER_STATUS_FAILED,
            "solver_message": status_text,
            "solver_iterations": iterations,
            "requested_action": requested,
            "forced_trigger": forced,
            "guard_forced": guard_forced,
            "mpc_solves": self.mpc_solves,
            "mpc_time_s": self.mpc_time_s,
            "solver_failures": self.solver_failures,
            "x_hat": self._x.copy(),
            "x_bar": self._x_bar.copy(),
        }


def _assert_identical(new: Any, old: Any, where: str) -> None:
    assert type(new) is type(old), f"{where}: type {type(new)} != {type(old)}"
    if isinstance(old, np.ndarray):
        assert new.dtype == old.dtype and new.shape == old.shape, where
        assert new.tobytes() == old.tobytes(), f"{where}: {new!r} != {old!r}"
    elif isinstance(old, dict):
        assert list(new) == list(old), f"{where}: keys {list(new)} != {list(old)}"
        for key in old:
            _assert_identical(new[key], old[key], f"{where}[{key!r}]")
    elif isinstance(old, tuple):
        assert len(new) == len(old), where
        for index, (a, b) in enumerate(zip(new, old, strict=True)):
            _assert_identical(a, b, f"{where}[{index}]")
    elif isinstance(old, float):
        # repr round-trips a float exactly: equal reprs are equal bits (-0.0 and nan included).
        assert repr(new) == repr(old), f"{where}: {new!r} != {old!r}"
    else:
        assert new == old, f"{where}: {new!r} != {old!r}"


VARIANTS: dict[str, dict[str, Any]] = {
    "paper": {},
    "steps_since_event": {"observation": {"steps_since_event": True}},
    "features": {"observation": {"kind": "features"}},
    "stale_model": {"scenario": {"stale_prediction": "model"}},
    "guard": {"guard": {"max_steps_since_event": 7, "max_tracking_error_m": 0.6}},
    "short_horizon": {"mpc": {"horizon": 3}, "rho_c": 0.05},
    "uncompiled": {"mpc": {"compile": False}},  # CasADi's virtual machine, no C code
}


def _action_sequences(seed: int, steps: int) -> list[list[int]]:
    rng = np.random.default_rng(seed)
    return [
        [0] * steps,  # coasting from the first plan: the car diverges (terminated)
        [int(a) for a in rng.random(steps) < 0.3],
        [int(a) for a in rng.random(steps) < 0.1],
        [1 if k % 9 == 0 else 0 for k in range(steps)],
        [int(a) for a in rng.random(steps) < 0.7],
    ]


def _compare_runs(config: RunConfig, *, training: bool = False, seed: int = 0) -> int:
    new = EventTriggeredMPCEnv(config, record_solve_time=False, training=training)
    old = _ReferenceEnv(config, record_solve_time=False, training=training)
    compared = 0
    steps = config.scenario.steps_per_episode
    for episode, actions in enumerate(_action_sequences(seed, steps)):
        options: dict[str, Any] | None = {"randomize": True} if episode % 2 else None
        if training and episode == 3:
            options = None
        first = (seed + episode, options)
        _assert_identical(
            new.reset(seed=first[0], options=first[1]),
            old.reset(seed=first[0], options=first[1]),
            f"episode {episode} reset",
        )
        for k, action in enumerate(actions):
            request: int | np.int64 = np.int64(action) if k % 2 else action
            result_new = new.step(request)
            result_old = old.step(request)
            _assert_identical(result_new, result_old, f"episode {episode} step {k}")
            compared += 1
            if result_old[2] or result_old[3]:
                break
    return compared


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_fast_path_matches_the_reference_step_bit_for_bit(variant: str) -> None:
    config = RunConfig.model_validate({"algorithm": "always", **VARIANTS[variant]})
    assert _compare_runs(config, seed=len(variant)) > 100


def test_fast_path_matches_the_reference_for_the_training_env() -> None:
    config = RunConfig.model_validate(
        {
            "algorithm": "always",
            "reward_scale": 0.25,
            "scenario": {"train_initial_state_noise": [0.0, 0.5, 0.2, 0.05, 0.02, 0.02]},
        }
    )
    assert _compare_runs(config, training=True, seed=3) > 100


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")
@pytest.mark.parametrize("stale_prediction", ["freeze", "model"])
def test_fast_path_matches_the_reference_at_the_observation_limit_and_overflow(
    stale_prediction: str,
) -> None:
    """Starts far outside the operating range: observations clipped at the limit, and a plant
    (and model) whose state overflows, ending the episode through the non-finite checks."""
    config = RunConfig.model_validate(
        {"algorithm": "always", "scenario": {"stale_prediction": stale_prediction}}
    )
    new = EventTriggeredMPCEnv(config, record_solve_time=False)
    old = _ReferenceEnv(config, record_solve_time=False)
    overflowed = 0
    starts = (
        [-2e6, 10.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1e7, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1e150, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1e200, 0.0, 0.0, 0.0, 0.0],
        [0.0, 1e-3, 0.0, 2.0, 0.0, 3.0],
    )
    for start in starts:
        options = {"initial_state": start}
        _assert_identical(
            new.reset(seed=1, options=options), old.reset(seed=1, options=options), "reset"
        )
        for k in range(20):  # clipped from the start; the overflow ends the episode at once
            action = int(k % 3 == 0)
            result_old = old.step(action)
            _assert_identical(new.step(action), result_old, f"{start} step {k}")
            if result_old[2] or result_old[3]:
                overflowed += result_old[2] and result_old[4]["stage_cost"] == (
                    config.mpc.q_tracking * config.scenario.divergence_threshold_m2
                )
                break
    assert overflowed >= 1
