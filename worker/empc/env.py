"""The event-triggered MPC environment (paper eq. 9 and Algorithm 1) for Gymnasium."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import casadi as ca
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from worker.config import RunConfig
from worker.config.paths import SinePath
from worker.empc.codegen import NumericFunction, compile_functions
from worker.empc.cost import stage_cost, tracking_error
from worker.empc.nmpc import NMPC
from worker.empc.paths import ReferencePath
from worker.empc.plant import PLANT_RK4_SUBSTEPS, plant_step_expression
from worker.empc.vehicle import (
    INPUT_SIZE,
    L_X,
    L_Y,
    PSI,
    STATE_SIZE,
    STEERING,
    TORQUE,
    V_X,
    V_Y,
    YAW_RATE,
    model_parameters,
    plant_parameters,
    rk4_step,
    vehicle_rhs_function,
)

SOLVER_STATUS_NO_SOLVE = 0
SOLVER_STATUS_SOLVED = 1
SOLVER_STATUS_FAILED = 2
# Finite observation bounds (SI units); far beyond anything a non-diverged episode reaches.
OBSERVATION_LIMIT = 1e6

# The features observation (``observation.kind = "features"``): names and fixed scales, chosen
# so that every entry of an always-triggering episode, and of a periodic-5 one, from x0 and from
# the randomised starts stays within [-10, 10] (tested; measured maxima 1.75 for always and 6.4
# for periodic 5 over 100 starts; steps_since_event grows without bound while no solve succeeds).
FEATURE_NAMES: tuple[str, ...] = (
    "sin_phase",  # sin(2 pi l_x / P); other paths: sin of the path tangent's direction
    "cos_phase",  # cos(2 pi l_x / P); other paths: cos of the path tangent's direction
    "lateral_error",  # (l_y - l_y_ref(l_x)) / FEATURE_LATERAL_ERROR_M
    "heading_error",  # wrap(psi - atan(path slope at l_x)) / FEATURE_HEADING_ERROR_RAD
    "v_x",  # v_x / FEATURE_V_X_MPS
    "v_y",  # v_y / FEATURE_V_Y_MPS
    "yaw_rate",  # r / FEATURE_YAW_RATE_RADPS
    "plan_lateral_deviation",  # (e(x_hat) - e(x_bar)) / FEATURE_PLAN_LATERAL_M
    "plan_heading_deviation",  # wrap(psi_hat - psi_bar) / FEATURE_PLAN_HEADING_RAD
    "steps_since_event",  # k / p
    "plan_steps_left",  # max(0, p - k) / p
)
FEATURE_SIZE = len(FEATURE_NAMES)
FEATURE_LATERAL_ERROR_M = 1.0
FEATURE_HEADING_ERROR_RAD = 0.5
FEATURE_V_X_MPS = 10.0
FEATURE_V_Y_MPS = 1.0
FEATURE_YAW_RATE_RADPS = 1.0
FEATURE_PLAN_LATERAL_M = 0.25
FEATURE_PLAN_HEADING_RAD = 0.05
_TWO_PI = 2.0 * math.pi

# The info dict's keys in their order; the values are those of a step without a solve (the
# entries every step sets are placeholders). ``_info`` copies it.
_INFO_TEMPLATE: dict[str, Any] = {
    "t": 0.0,
    "l_x": 0.0,
    "l_y": 0.0,
    "l_y_ref": 0.0,
    "tracking_error": 0.0,
    "a": 0,
    "T_f": 0.0,
    "beta_f": 0.0,
    "stage_cost": 0.0,
    "solver_status": SOLVER_STATUS_NO_SOLVE,
    "solve_time_s": 0.0,
    "steps_since_event": 0,
    "forced": 0,
    "solver_failed": False,
    "solver_message": "",
    "solver_iterations": 0,
    "requested_action": 0,
    "forced_trigger": False,
    "guard_forced": False,
    "mpc_solves": 0,
    "mpc_time_s": 0.0,
    "solver_failures": 0,
    "x_hat": None,
    "x_bar": None,
}


def resolve_config(config: RunConfig | None, overrides: dict[str, Any]) -> RunConfig:
    """``config`` (default: the ``always`` baseline) with ``overrides`` applied and re-validated."""
    base = config if config is not None else RunConfig(algorithm="always")
    if not overrides:
        return base
    merged = base.model_dump(mode="json")
    for key, value in overrides.items():
        if key in ("scenario", "mpc", "observation", "guard") and isinstance(value, dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value.model_dump(mode="json") if hasattr(value, "model_dump") else value
    return RunConfig.model_validate(merged)


def plant_step_function(config: RunConfig, *, nominal: bool = False) -> ca.Function:
    """(x, u) -> plant x_next and [l(x_next, u), e(x_next), checksum]: the checksum (a sum that is
    non-finite exactly when a plant output is) in one vector with the scalars, read in one call.
    The plant's RK4 sub-steps are all in this one compiled call. ``nominal``: the MPC's own
    prediction model (its vehicle, ``mpc.rk4_substeps``) in place of the plant, the same outputs
    (``worker.empc.rollout``'s nominal model)."""
    scenario, mpc = config.scenario, config.mpc
    x = ca.SX.sym("x", STATE_SIZE)
    u = ca.SX.sym("u", INPUT_SIZE)
    if nominal:
        model = vehicle_rhs_function(model_parameters(scenario.vehicle), "model_rhs")
        x_next = rk4_step(model, x, u, scenario.dt_s, mpc.rk4_substeps)
    else:
        plant = plant_parameters(scenario.vehicle, scenario.plant_mismatch)
        x_next = plant_step_expression(x, u, scenario.dt_s, plant, PLANT_RK4_SUBSTEPS)
    cost = stage_cost(x_next, u, scenario, mpc)
    error = tracking_error(x_next, scenario)
    return ca.Function(
        "empc_rollout_nominal_step" if nominal else "empc_env_plant_step",
        [x, u],
        [x_next, ca.vertcat(cost, error, ca.sum1(x_next) + cost + error)],
        ["x", "u"],
        ["x_next", "scalars"],
    )


def model_step_function(config: RunConfig) -> ca.Function:
    """(x_bar, u) -> the MPC model's x_bar_next and its checksum (non-finite exactly when an
    output is): needed only past the horizon with ``stale_prediction = "model"``."""
    scenario, mpc = config.scenario, config.mpc
    x_bar = ca.SX.sym("x_bar", STATE_SIZE)
    u = ca.SX.sym("u", INPUT_SIZE)
    model = vehicle_rhs_function(model_parameters(scenario.vehicle), "model_rhs")
    x_bar_next = rk4_step(model, x_bar, u, scenario.dt_s, mpc.rk4_substeps)
    return ca.Function(
        "empc_env_model_step",
        [x_bar, u],
        [x_bar_next, ca.sum1(x_bar_next)],
        ["x_bar", "u"],
        ["x_bar_next", "model_check"],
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
    ``observation.steps_since_event`` a 13th entry holds j. With ``observation.kind =
    "features"``: ``Box(-1e6, 1e6, (11,), float32)``, the path-relative scaled features of
    ``FEATURE_NAMES`` (O(1); see ``docs/simulation.md``).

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

    ## Guard (safe eMPC, ``config.guard``)
    With a bound set, a step whose policy asks for no solve is solved anyway when the plan in
    force is ``guard.max_steps_since_event`` steps old or more, or when ``|tracking error| >=
    guard.max_tracking_error_m`` at the state the decision is taken at. The forced solve is the
    executed action (``info["a"] = 1``, counted in A_f, charged rho_c); ``info["guard_forced"]``
    and the trace's ``forced`` column mark it. Step 0's forced solve is not a guard solve.

    ## Training env (``training=True``)
    The env a learner trains on: its rewards are multiplied by ``config.reward_scale`` (the
    unscaled one is ``info["unscaled_reward"]`` when the scale is not 1), and a reset without
    options starts from x0 plus Gaussian noise of std ``scenario.train_initial_state_noise``
    (when set) drawn from the env's seeded generator.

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
        self,
        config: RunConfig | None = None,
        *,
        record_solve_time: bool = True,
        training: bool = False,
        **overrides: Any,
    ) -> None:
        super().__init__()
        self.config = resolve_config(config, overrides)
        # Wall times differ between identical runs; without them every info dict is reproducible
        # (Gymnasium's determinism check, trace comparisons). Counts and plans are unaffected.
        self.record_solve_time = record_solve_time
        self.training = training
        self.scenario = self.config.scenario
        self.mpc_config = self.config.mpc
        self.rho_c = float(self.config.rho_c)
        self.dt_s = float(self.scenario.dt_s)
        self.steps_per_episode = self.scenario.steps_per_episode
        self.horizon = self.mpc_config.horizon
        self._roll_stale_prediction = self.scenario.stale_prediction == "model"
        self.nmpc = NMPC(self.scenario, self.mpc_config)
        # The untriggered step is the hot path (issue #18): the compiled functions are evaluated
        # on their preallocated buffers directly (no per-step arrays, no argument loop).
        plant_function = plant_step_function(self.config)
        model_function = model_step_function(self.config)
        compiled = compile_functions(
            [plant_function, model_function], "empc_env", enabled=self.mpc_config.compile
        )
        # Held by the env: the buffers (and the memory the arrays below point into) live as
        # long as these objects.
        self._plant_step = plant = NumericFunction(compiled[plant_function.name()])
        (self._plant_x, self._plant_u), self._plant_evaluate = plant.inputs, plant.evaluate
        self._plant_x_next, self._plant_scalars = plant.outputs
        self._model_step = model = NumericFunction(compiled[model_function.name()])
        (self._model_x_bar, self._model_u), self._model_evaluate = model.inputs, model.evaluate
        self._model_x_bar_next, self._model_check = model.outputs
        self._last_plan_index = self.horizon - 1
        observation = self.config.observation
        self._observe_steps_since_event = observation.steps_since_event
        # (state, x_bar as lists of floats) -> observation
        self._observation: Callable[[list[float], list[float]], np.ndarray]
        if observation.kind == "features":
            self._observation_size = FEATURE_SIZE
            self._observation = self._feature_observation
        else:
            self._observation_size = 2 * STATE_SIZE + int(self._observe_steps_since_event)
            self._observation = self._paper_observation
        path = self.scenario.path
        self._reference_path = ReferencePath(path)
        self._sine_path = isinstance(path, SinePath)
        self._path_amplitude = float(path.amplitude_m) if isinstance(path, SinePath) else 0.0
        self._path_wavenumber = (
            _TWO_PI / float(path.period_m) if isinstance(path, SinePath) else 0.0
        )
        self.observation_space = spaces.Box(
            -OBSERVATION_LIMIT, OBSERVATION_LIMIT, shape=(self._observation_size,), dtype=np.float32
        )
        self.action_space = spaces.Discrete(2)
        guard = self.config.guard
        self._guard_enabled = guard.enabled
        self._guard_max_steps = guard.max_steps_since_event
        self._guard_max_error = guard.max_tracking_error_m
        self._reward_scale = float(self.config.reward_scale) if training else 1.0
        self._divergence_threshold_m2 = self.scenario.divergence_threshold_m2
        train_noise = self.scenario.train_initial_state_noise
        self._train_noise = (
            np.asarray(train_noise, dtype=float) if training and train_noise is not None else None
        )
        self._initial_state = np.asarray(self.scenario.initial_state, dtype=float)
        self._noise = np.asarray(self.scenario.initial_state_noise, dtype=float)
        measurement_noise = self.scenario.measurement_noise_std
        self._measurement_noise = (
            np.asarray(measurement_noise, dtype=float) if measurement_noise is not None else None
        )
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
        elif self._train_noise is not None and options.get("initial_state") is None:
            x0 = x0 + self.np_random.normal(0.0, 1.0, STATE_SIZE) * self._train_noise
        self._reset_state(x0)
        state, bar = self._x.tolist(), self._x_bar.tolist()
        measured = state if self._measurement_noise is None else self._x_hat.tolist()
        return self._observation(measured, bar), self._info(
            0, 0, False, False, SOLVER_STATUS_NO_SOLVE, 0.0, 0.0, 0, "", state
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
            solution = self.nmpc.solve(self._x_hat, self._u_prev, shift=self._steps_since_event)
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
        steps = self._steps_since_event
        u = self._plan_U[steps if steps < self._last_plan_index else self._last_plan_index]
        self._plant_x[:] = self._x
        self._plant_u[:] = u
        self._plant_evaluate()
        stage, error, plant_check = self._plant_scalars.tolist()
        steps += 1
        self._steps_since_event = steps
        within_plan = steps <= self.horizon
        terminated = False
        reward = -stage * self.dt_s - self.rho_c * executed
        rolled_forward = not within_plan and self._roll_stale_prediction
        finite = math.isfinite(plant_check)
        if finite and rolled_forward:
            self._model_x_bar[:] = self._x_bar
            self._model_u[:] = u
            self._model_evaluate()
            finite = math.isfinite(self._model_check[0])
        if not finite:
            # The plant left the model's domain (e.g. v_x -> 0): end the episode as diverged,
            # keeping the last finite state so that nothing non-finite is ever reported.
            stage = self.mpc_config.q_tracking * self.scenario.divergence_threshold_m2
            reward = -stage * self.dt_s - self.rho_c * executed - self.scenario.divergence_penalty
            terminated = True
        else:
            self._x = self._plant_x_next.copy()
            if within_plan:
                self._x_bar = self._plan_X[steps]
            elif rolled_forward:
                self._x_bar = self._model_x_bar_next.copy()
            else:  # "freeze": the plan's last predicted state, so x_hat - x_bar grows
                self._x_bar = self._plan_X[self.horizon]
            self._error = error
            self._measure()
            if error**2 > self._divergence_threshold_m2:
                reward -= self.scenario.divergence_penalty
                terminated = True
        self._u_prev = u
        self._step_index += 1
        truncated = not terminated and self._step_index >= self.steps_per_episode
        self._done = terminated or truncated
        state, bar = self._x.tolist(), self._x_bar.tolist()
        info = self._info(
            executed,
            requested,
            forced,
            guard_forced,
            status,
            solve_time_s,
            stage,
            iterations,
            status_text,
            state,
        )
        info["terminated_by_divergence"] = terminated
        if self._reward_scale != 1.0:
            info["unscaled_reward"] = float(reward)
            reward *= self._reward_scale
        measured = state if self._measurement_noise is None else self._x_hat.tolist()
        return self._observation(measured, bar), float(reward), terminated, truncated, info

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
        self._measure()
        self._steps_since_event = 0
        self._step_index = 0
        self._done = False
        self.mpc_solves = 0
        self.mpc_time_s = 0.0
        self.solver_failures = 0

    def _reference(self, l_x: float) -> float:
        return self._reference_path.value(l_x)

    def _tracking_error(self) -> float:
        return float(self._x[L_Y] - self._reference(float(self._x[L_X])))

    def _measure(self) -> None:
        """The measured state ``x_hat`` (what the MPC, the policy and the guard see) and its
        tracking error: the true state, or it plus ``scenario.measurement_noise_std`` noise."""
        if self._measurement_noise is None:
            self._x_hat = self._x
            self._measured_error = self._error
            return
        noise = self.np_random.normal(0.0, 1.0, STATE_SIZE) * self._measurement_noise
        self._x_hat = self._x + noise
        self._measured_error = float(self._x_hat[L_Y] - self._reference(float(self._x_hat[L_X])))

    def _guard_fires(self) -> bool:
        """A guard bound is reached at the current (decision) state."""
        max_steps = self._guard_max_steps
        if max_steps is not None and self._steps_since_event >= max_steps:
            return True
        max_error = self._guard_max_error
        return max_error is not None and abs(self._measured_error) >= max_error

    def _paper_observation(self, state: list[float], bar: list[float]) -> np.ndarray:
        """``x_hat``, ``x_bar`` (and j) as float32, from the lists of the states' floats."""
        values: list[float] = state + bar
        if self._observe_steps_since_event:
            values.append(self._steps_since_event)
        observation = np.array(values, dtype=np.float32)
        # A safety net only: no non-diverged episode comes near the limit. Clipping changes
        # nothing when every |value| <= the limit, which the one cheap test proves (hypot is at
        # least every |value|; nan or inf make it fail, and then clipping runs as always).
        if not math.hypot(*values) <= OBSERVATION_LIMIT:
            np.minimum(observation, OBSERVATION_LIMIT, out=observation)
            np.maximum(observation, -OBSERVATION_LIMIT, out=observation)
        return observation

    def _feature_observation(self, x: list[float], x_bar: list[float]) -> np.ndarray:
        """The path-relative features of ``FEATURE_NAMES``, each divided by its fixed scale
        (``x``, ``x_bar``: the states' floats)."""
        error = self._measured_error
        psi = x[PSI]
        if self._sine_path:
            amplitude, wavenumber = self._path_amplitude, self._path_wavenumber
            phase = wavenumber * x[L_X]
            sin_phase, cos_phase = math.sin(phase), math.cos(phase)
            path_heading = math.atan(amplitude * wavenumber * cos_phase)
            bar_error = x_bar[L_Y] - amplitude * math.sin(wavenumber * x_bar[L_X])
        else:
            # No period to take a phase of: the first two features are the sine and cosine of
            # the path tangent's direction, which say where the path turns just as well.
            reference = self._reference_path
            path_heading = reference.heading(x[L_X])
            sin_phase, cos_phase = math.sin(path_heading), math.cos(path_heading)
            bar_error = x_bar[L_Y] - reference.value(x_bar[L_X])
        k = self._steps_since_event
        p = self.horizon
        values = (
            sin_phase,
            cos_phase,
            error / FEATURE_LATERAL_ERROR_M,
            math.remainder(psi - path_heading, _TWO_PI) / FEATURE_HEADING_ERROR_RAD,
            x[V_X] / FEATURE_V_X_MPS,
            x[V_Y] / FEATURE_V_Y_MPS,
            x[YAW_RATE] / FEATURE_YAW_RATE_RADPS,
            (error - bar_error) / FEATURE_PLAN_LATERAL_M,
            math.remainder(psi - x_bar[PSI], _TWO_PI) / FEATURE_PLAN_HEADING_RAD,
            k / p,
            max(0, p - k) / p,
        )
        observation = np.array(values, dtype=np.float32)
        # A safety net only: every feature is bounded while the episode runs (the test of
        # ``_paper_observation``: clipping changes nothing when it passes).
        if not math.hypot(*values) <= OBSERVATION_LIMIT:
            np.minimum(observation, OBSERVATION_LIMIT, out=observation)
            np.maximum(observation, -OBSERVATION_LIMIT, out=observation)
        return observation

    def _info(
        self,
        action: int,
        requested: int,
        forced: bool,
        guard_forced: bool,
        status: int,
        solve_time_s: float,
        stage_cost: float,
        iterations: int,
        status_text: str,
        state: list[float],
    ) -> dict[str, Any]:
        """The info dict; ``state``: ``self._x.tolist()`` (Python floats, the values of
        ``float(x[i])``, computed once per step for the info and the observation)."""
        # A copy of the template (the keys in their order, the no-solve entries) and the
        # entries of this step: several times cheaper than a 24-entry dict literal.
        info = _INFO_TEMPLATE.copy()
        l_y = state[L_Y]
        applied = self._u_prev.tolist()
        info["t"] = self._step_index * self.dt_s
        info["l_x"] = state[L_X]
        info["l_y"] = l_y
        info["l_y_ref"] = l_y - self._error
        info["tracking_error"] = self._error
        info["a"] = action
        info["T_f"] = applied[TORQUE]
        info["beta_f"] = applied[STEERING]
        info["stage_cost"] = stage_cost
        info["steps_since_event"] = self._steps_since_event
        info["requested_action"] = requested
        info["mpc_solves"] = self.mpc_solves
        info["mpc_time_s"] = self.mpc_time_s
        info["solver_failures"] = self.solver_failures
        info["x_hat"] = self._x_hat.copy()
        if self._measurement_noise is not None:
            # What a trigger rule may read (the true error in "tracking_error" is for scoring).
            info["measured_tracking_error"] = self._measured_error
        info["x_bar"] = self._x_bar.copy()
        no_solve = status == SOLVER_STATUS_NO_SOLVE and not (forced or guard_forced)
        if not no_solve or iterations or status_text or solve_time_s:
            info["solver_status"] = status
            info["solve_time_s"] = solve_time_s
            info["forced"] = 1 if guard_forced else 0
            info["solver_failed"] = status == SOLVER_STATUS_FAILED
            info["solver_message"] = status_text
            info["solver_iterations"] = iterations
            info["forced_trigger"] = forced
            info["guard_forced"] = guard_forced
        return info
