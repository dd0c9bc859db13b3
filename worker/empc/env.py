"""The event-triggered MPC environment (paper eq. 9 and Algorithm 1) for Gymnasium."""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from worker.config import RunConfig
from worker.empc.codegen import NumericFunction, compile_functions
from worker.empc.cost import stage_cost, tracking_error
from worker.empc.nmpc import NMPC
from worker.empc.plant import PLANT_RK4_SUBSTEPS, plant_step_expression
from worker.empc.vehicle import (
    INPUT_SIZE,
    L_X,
    L_Y,
    MPC_MODEL_PARAMETERS,
    PLANT_PARAMETERS,
    STATE_SIZE,
    STEERING,
    TORQUE,
    rk4_step,
    vehicle_rhs_function,
)

SOLVER_STATUS_NO_SOLVE = 0
SOLVER_STATUS_SOLVED = 1
SOLVER_STATUS_FAILED = 2
# Finite observation bounds (SI units); far beyond anything a non-diverged episode reaches.
OBSERVATION_LIMIT = 1e6


def resolve_config(config: RunConfig | None, overrides: dict[str, Any]) -> RunConfig:
    """``config`` (default: the ``always`` baseline) with ``overrides`` applied and re-validated."""
    base = config if config is not None else RunConfig(algorithm="always")
    if not overrides:
        return base
    merged = base.model_dump(mode="json")
    for key, value in overrides.items():
        if key in ("scenario", "mpc") and isinstance(value, dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value.model_dump(mode="json") if hasattr(value, "model_dump") else value
    return RunConfig.model_validate(merged)


def _closed_loop_step_function(config: RunConfig) -> ca.Function:
    """(x, u, x_bar) -> plant x_next, model-predicted x_bar_next, l(x_next, u), e(x_next), and
    two checksums (sums that are non-finite exactly when a plant or a model output is)."""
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


class EventTriggeredMPCEnv(gym.Env[np.ndarray, np.int64]):
    """Event-triggered MPC of the path-following vehicle: the agent decides when to re-solve.

    Each step the agent chooses whether the nonlinear MPC is solved from the measured state; the
    input applied is the first element of the new plan, or, without a trigger, the element of the
    stored plan shifted by the steps since it was computed (the last element is held once the plan
    runs out). The plant (a mismatched vehicle model) is then simulated over one sampling interval.

    ## Action Space
    ``Discrete(2)``: 0 = follow the stored plan, 1 = trigger the MPC (solve and apply U(1)).

    ## Observation Space
    ``Box(-1e6, 1e6, (12,), float32)``: ``x_hat`` (the measured state after the step) followed by
    ``x_bar`` (the prediction of that same state by the last successful plan: ``X[j]`` with j the
    steps since that plan was computed). Past the horizon (j > p), ``scenario.stale_prediction``
    decides: ``freeze`` (default, the authors' code) keeps ``X[p]``, the plan's last predicted
    state, so ``x_hat - x_bar`` grows with staleness; ``model`` propagates the MPC model further
    under the held input. State order ``[l_x, v_x, l_y, v_y, psi, r]``. With
    ``scenario.observe_steps_since_event`` a 13th entry holds j.

    ## Past the horizon
    The held input is the plan's last element U[p-1]. With ``mpc.terminal_weight = 0`` the
    terminal state is not costed, so that element is exactly [0, 0]: a car past its plan coasts
    with no torque and no steering (as in the authors' code).

    ## Rewards
    ``r_t = -l(x_hat_{t+1}, u_t) dt - rho_c a_t`` (eq. 13) with the MPC's stage cost evaluated on
    the state after the step and the input applied, ``a_t`` the trigger actually executed; an extra
    ``-scenario.divergence_penalty`` on divergence.

    ## Starting State
    ``scenario.initial_state``; ``reset(options={"initial_state": [...]})`` sets it,
    ``reset(options={"randomize": True})`` adds Gaussian noise with std
    ``scenario.initial_state_noise`` drawn from the env's seeded generator.

    ## First step
    There is no plan before the first solve, so step 0 is a forced trigger: whatever the action, the
    MPC is solved at t = 0. The executed action (1) is what ``info["a"]`` reports, what A_f counts
    and what the reward charges ``rho_c`` for; ``info["forced_trigger"]`` marks it and
    ``info["requested_action"]`` keeps the agent's choice. Should that solve fail, the fallback plan
    is zero input (its predictions: the MPC model rolled out from x0).

    ## Solver failures
    A failed solve never ends the episode: the previous plan stays in force, shifted as if no
    trigger had happened; ``info["solver_status"] == 2`` and ``info["solver_failures"]`` counts
    them.
    The step still counts as a trigger (the computation was spent).

    ## Episode End
    Terminated when the squared tracking error exceeds ``scenario.divergence_threshold_m2``
    (or the plant state becomes non-finite); truncated after ``scenario.steps_per_episode`` steps.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (Gymnasium's convention)

    # Episode state (set by ``_reset_state``).
    _x: np.ndarray
    _x_bar: np.ndarray
    _u_prev: np.ndarray
    _plan_U: np.ndarray
    _plan_X: np.ndarray
    _error: float  # tracking error of _x (m)
    _steps_since_event: int
    _step_index: int
    _done: bool
    mpc_solves: int
    mpc_time_s: float
    solver_failures: int

    def __init__(
        self, config: RunConfig | None = None, *, record_solve_time: bool = True, **overrides: Any
    ) -> None:
        super().__init__()
        self.config = resolve_config(config, overrides)
        # Wall times differ between identical runs; without them every info dict is reproducible
        # (Gymnasium's determinism check, trace comparisons). Counts and plans are unaffected.
        self.record_solve_time = record_solve_time
        self.scenario = self.config.scenario
        self.mpc_config = self.config.mpc
        self.rho_c = float(self.config.rho_c)
        self.dt_s = float(self.scenario.dt_s)
        self.steps_per_episode = self.scenario.steps_per_episode
        self.horizon = self.mpc_config.horizon
        self._roll_stale_prediction = self.scenario.stale_prediction == "model"
        self.nmpc = NMPC(self.scenario, self.mpc_config)
        step_function = _closed_loop_step_function(self.config)
        compiled = compile_functions([step_function], "empc_env", enabled=self.mpc_config.compile)
        self._closed_loop_step = NumericFunction(compiled[step_function.name()])
        self._observation_size = 2 * STATE_SIZE + int(self.scenario.observe_steps_since_event)
        self.observation_space = spaces.Box(
            -OBSERVATION_LIMIT, OBSERVATION_LIMIT, shape=(self._observation_size,), dtype=np.float32
        )
        self.action_space = spaces.Discrete(2)
        self._initial_state = np.asarray(self.scenario.initial_state, dtype=float)
        self._noise = np.asarray(self.scenario.initial_state_noise, dtype=float)
        self._reset_state(self._initial_state)

    # --- gymnasium API ------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"initial_state", "randomize"}
        if unknown:
            raise ValueError(f"options: unknown keys {sorted(unknown)} (initial_state, randomize)")
        x0 = self._initial_state.copy()
        if options.get("initial_state") is not None:
            x0 = np.asarray(options["initial_state"], dtype=float).reshape(-1)
            if x0.shape != (STATE_SIZE,) or not np.all(np.isfinite(x0)):
                raise ValueError("options.initial_state: must be 6 finite numbers")
        if options.get("randomize"):
            x0 = x0 + self.np_random.normal(0.0, 1.0, STATE_SIZE) * self._noise
        self._reset_state(x0)
        return self._observation(), self._info(
            action=0,
            requested=0,
            forced=False,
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
        x_next, x_bar_model, cost, error, plant_check, model_check = self._closed_loop_step(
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
            # The plant left the model's domain (e.g. v_x -> 0): end the episode as diverged,
            # keeping the last finite state so that nothing non-finite is ever reported.
            stage = self.mpc_config.q_tracking * self.scenario.divergence_threshold_m2
            reward = -stage * self.dt_s - self.rho_c * executed - self.scenario.divergence_penalty
            terminated = True
        else:
            self._x = x_next.copy()
            if within_plan:
                self._x_bar = self._plan_X[self._steps_since_event]
            elif rolled_forward:
                self._x_bar = x_bar_model.copy()
            else:  # "freeze": the plan's last predicted state, so x_hat - x_bar grows
                self._x_bar = self._plan_X[self.horizon]
            self._error = float(error[0])
            if self._error**2 > self.scenario.divergence_threshold_m2:
                reward -= self.scenario.divergence_penalty
                terminated = True
        self._u_prev = u
        self._step_index += 1
        truncated = not terminated and self._step_index >= self.steps_per_episode
        self._done = terminated or truncated
        info = self._info(
            action=executed,
            requested=requested,
            forced=forced,
            status=status,
            solve_time_s=solve_time_s,
            stage_cost=stage,
            iterations=iterations,
            status_text=status_text,
        )
        info["terminated_by_divergence"] = terminated
        return self._observation(), float(reward), terminated, truncated, info

    # --- internals ----------------------------------------------------------------------------

    def _reset_state(self, x0: np.ndarray) -> None:
        self.nmpc.reset()
        self._x = np.asarray(x0, dtype=float).copy()
        self._u_prev = np.zeros(INPUT_SIZE)
        # Fallback plan until the first successful solve: zero input, model predictions from x0.
        self._plan_U = np.zeros((self.horizon, INPUT_SIZE))
        self._plan_X = self.nmpc.rollout(self._x, self._plan_U)
        self._x_bar = self._x.copy()
        self._error = self._tracking_error()
        self._steps_since_event = 0
        self._step_index = 0
        self._done = False
        self.mpc_solves = 0
        self.mpc_time_s = 0.0
        self.solver_failures = 0

    def _reference(self, l_x: float) -> float:
        return self.scenario.path_amplitude_m * math.sin(
            2.0 * math.pi * l_x / self.scenario.path_period_m
        )

    def _tracking_error(self) -> float:
        return float(self._x[L_Y] - self._reference(float(self._x[L_X])))

    def _observation(self) -> np.ndarray:
        observation = np.empty(self._observation_size, dtype=np.float32)
        observation[:STATE_SIZE] = self._x
        observation[STATE_SIZE : 2 * STATE_SIZE] = self._x_bar
        if self.scenario.observe_steps_since_event:
            observation[2 * STATE_SIZE] = self._steps_since_event
        # A safety net only: no non-diverged episode comes near the limit.
        np.minimum(observation, OBSERVATION_LIMIT, out=observation)
        np.maximum(observation, -OBSERVATION_LIMIT, out=observation)
        return observation

    def _info(
        self,
        *,
        action: int,
        requested: int,
        forced: bool,
        status: int,
        solve_time_s: float,
        stage_cost: float,
        iterations: int,
        status_text: str,
    ) -> dict[str, Any]:
        l_y = float(self._x[L_Y])
        return {
            "t": self._step_index * self.dt_s,
            "l_x": float(self._x[L_X]),
            "l_y": l_y,
            "l_y_ref": l_y - self._error,
            "tracking_error": self._error,
            "a": action,
            "T_f": float(self._u_prev[TORQUE]),
            "beta_f": float(self._u_prev[STEERING]),
            "stage_cost": stage_cost,
            "solver_status": status,
            "solve_time_s": solve_time_s,
            "steps_since_event": self._steps_since_event,
            "solver_failed": status == SOLVER_STATUS_FAILED,
            "solver_message": status_text,
            "solver_iterations": iterations,
            "requested_action": requested,
            "forced_trigger": forced,
            "mpc_solves": self.mpc_solves,
            "mpc_time_s": self.mpc_time_s,
            "solver_failures": self.solver_failures,
            "x_hat": self._x.copy(),
            "x_bar": self._x_bar.copy(),
        }
