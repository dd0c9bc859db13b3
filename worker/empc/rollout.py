"""Closed-loop rollouts in C: K steps of ``EventTriggeredMPCEnv.step`` in one call.

``snapshot(env)`` copies what the env's step reads and writes (plant state, x_bar, the input
applied last, the plan in force, the tracking error, the step counters and the compiled SQP's
warm-start memory) into a ``Snapshot``; ``rollout(snapshot, rule_or_actions, steps)`` simulates
from it without touching the env and returns the per-step costs (-reward), the executed
triggers and the final snapshot. A rollout can start again from any snapshot, so one env state
can be branched many times (the ``lookahead`` trigger does).

The C (``sqp_c/rollout.c``, after ``sqp_c/sqp.c`` and the CasADi C of the env's own step
Functions in one translation unit, built and cached like the compiled SQP) mirrors the env's
step line by line: the same generated plant code, the same SQP from the same warm start, the
same plan shift and stale-prediction rule, the guard, the reward ``-l dt - rho_c a`` and the
divergence and truncation tests. When both SQP attempts of a solve fail, the C calls back into
Python, which runs ``NMPC.solve`` (the SQP again, then IPOPT) from the same warm-start memory on
a private NMPC: the env's fallback, step for step. ``tests/empc/test_rollout.py`` checks the
costs against the Python env.

Rules (``Always``, ``Never``, ``Period``, ``Threshold``, ``Lookahead``) decide from the snapshot
what the baseline trigger policies decide from the info dict of the step before. ``model``:
``plant`` simulates the true plant (exact: the env's own numbers); ``nominal`` simulates the
MPC's prediction model in its place (what a deployable lookahead can know).

Not covered: measurement noise (``scenario.measurement_noise_std``: the env draws it from its
generator; ``snapshot(env, measured=True)`` starts a nominal rollout from the measured state
instead) and the training env's ``reward_scale`` (costs here are unscaled).
"""

from __future__ import annotations

import ctypes
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from worker.config import RunConfig
from worker.empc.codegen import CompilationUnavailable, compile_source, generate_source
from worker.empc.compiled_sqp import DRIVER_SOURCE, sqp_prelude
from worker.empc.mpc_problem import stage_functions
from worker.empc.nmpc import NMPC
from worker.empc.sqp_python import C_CONSTANTS
from worker.empc.vehicle import INPUT_SIZE, STATE_SIZE
from worker.empc.vehicle import model_parameters as vehicle_model_parameters

if TYPE_CHECKING:
    from worker.empc.env import EventTriggeredMPCEnv

ROLLOUT_SOURCE = Path(__file__).with_name("sqp_c") / "rollout.c"
MODULE_NAME = "empc_rollout"

Model = Literal["plant", "nominal"]
MODELS: tuple[str, ...] = ("plant", "nominal")

# Rule kinds of rollout.c (RULE_*).
_ALWAYS, _NEVER, _PERIOD, _TRACKING_ERROR, _STATE_DEVIATION, _ERROR_OR_STEPS, _LOOKAHEAD = range(7)
_THRESHOLD_KINDS = {
    "tracking_error": _TRACKING_ERROR,
    "state_deviation": _STATE_DEVIATION,
    "tracking_error_or_steps": _ERROR_OR_STEPS,
}


# --- rules ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Always:
    """Solve at every step (``AlwaysTrigger``)."""


@dataclass(frozen=True)
class Never:
    """Never ask for a solve (step 0 and the guard still solve)."""


@dataclass(frozen=True)
class Period:
    """Solve at steps 0, k, 2k, ... of the episode (``PeriodicTrigger``)."""

    period_steps: int

    def __post_init__(self) -> None:
        if self.period_steps < 1:
            raise ValueError("period_steps: must be >= 1")


@dataclass(frozen=True)
class Threshold:
    """``ThresholdTrigger``: ``variant`` tracking_error, state_deviation or
    tracking_error_or_steps (with ``max_steps``)."""

    variant: str
    threshold: float
    max_steps: int | None = None

    def __post_init__(self) -> None:
        if self.variant not in _THRESHOLD_KINDS:
            raise ValueError(
                f"variant: {self.variant!r} is not one of {', '.join(_THRESHOLD_KINDS)}"
            )
        if not self.threshold > 0:
            raise ValueError("threshold: must be > 0")
        if self.variant == "tracking_error_or_steps":
            if self.max_steps is None or self.max_steps < 1:
                raise ValueError("max_steps: must be >= 1 with variant tracking_error_or_steps")
        elif self.max_steps is not None:
            raise ValueError("max_steps: only used by variant tracking_error_or_steps")


@dataclass(frozen=True)
class Lookahead:
    """At each step simulate both choices, each followed by ``base`` for ``horizon_steps`` steps
    (None: to the episode's end), and take the cheaper (a tie skips). ``passes`` k > 1 uses the
    (k-1)-pass lookahead as the base (rollout of the rollout). ``model``: what the branches
    simulate (``plant``: clairvoyant, a bound; ``nominal``: the MPC's model, deployable)."""

    base: Rule
    model: Model = "plant"
    horizon_steps: int | None = None
    passes: int = 1

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"model: {self.model!r} is not one of {', '.join(MODELS)}")
        if self.passes < 1:
            raise ValueError("passes: must be >= 1")
        if self.horizon_steps is not None and self.horizon_steps < 1:
            raise ValueError("horizon_steps: must be >= 1 or None (to the episode's end)")


Rule = Always | Never | Period | Threshold | Lookahead


class _Rule(ctypes.Structure):
    """``empc_rollout_rule`` of rollout.c."""

    _fields_ = (
        ("kind", ctypes.c_int),
        ("period", ctypes.c_int),
        ("max_steps", ctypes.c_int),
        ("base", ctypes.c_int),
        ("horizon", ctypes.c_int),
        ("nominal", ctypes.c_int),
        ("threshold", ctypes.c_double),
    )


def _flatten(rule: Rule, rows: list[_Rule]) -> int:
    """Append ``rule`` (its bases first) to ``rows``; its index."""
    if isinstance(rule, Lookahead):
        index = _flatten(rule.base, rows)
        for _ in range(rule.passes):  # pass k's base is pass k - 1
            rows.append(
                _Rule(
                    kind=_LOOKAHEAD,
                    base=index,
                    horizon=rule.horizon_steps or 0,
                    nominal=int(rule.model == "nominal"),
                )
            )
            index = len(rows) - 1
        return index
    if isinstance(rule, Always):
        row = _Rule(kind=_ALWAYS)
    elif isinstance(rule, Never):
        row = _Rule(kind=_NEVER)
    elif isinstance(rule, Period):
        row = _Rule(kind=_PERIOD, period=rule.period_steps)
    elif isinstance(rule, Threshold):
        row = _Rule(
            kind=_THRESHOLD_KINDS[rule.variant],
            threshold=rule.threshold,
            max_steps=rule.max_steps or 0,
        )
    else:
        raise TypeError(f"rule: {rule!r} is not a rollout rule")
    rows.append(row)
    return len(rows) - 1


@dataclass(frozen=True)
class CompiledRule:
    """A rule as rollout.c reads it (``table``, the rule's ``index`` in it) with its lookahead
    branch cache (``cache``, None without a lookahead): keep one across the decisions of an
    episode so that each decision can reuse the branch the previous one chose."""

    rule: Rule
    table: ctypes.Array[_Rule]
    index: int
    cache: np.ndarray | None

    @property
    def cache_address(self) -> int | None:
        return None if self.cache is None else int(self.cache.ctypes.data)


# --- the C library ----------------------------------------------------------------------------


class _Problem(ctypes.Structure):
    """``empc_rollout_problem`` of rollout.c."""

    _fields_ = (
        ("settings", ctypes.c_void_p),
        ("work", ctypes.c_void_p),
        ("fallback", ctypes.c_void_p),
        ("dt", ctypes.c_double),
        ("rho_c", ctypes.c_double),
        ("divergence_threshold", ctypes.c_double),
        ("divergence_penalty", ctypes.c_double),
        ("q_tracking", ctypes.c_double),
        ("guard_max_error", ctypes.c_double),
        ("has_guard_error", ctypes.c_int),
        ("guard_max_steps", ctypes.c_int),
        ("steps_per_episode", ctypes.c_int),
        ("max_iterations", ctypes.c_int),
        ("stale_model", ctypes.c_int),
    )


_FALLBACK = ctypes.CFUNCTYPE(
    ctypes.c_int,
    ctypes.c_void_p,
    ctypes.c_void_p,
    ctypes.c_int,
    ctypes.c_void_p,
    ctypes.c_void_p,
    ctypes.c_void_p,
)


def _doubles(address: int, count: int) -> np.ndarray:
    return np.ctypeslib.as_array(ctypes.cast(address, ctypes.POINTER(ctypes.c_double)), (count,))


def generate_rollout_source(config: RunConfig) -> str:
    """The translation unit: CasADi's C of the SQP's stage and tracking Functions and of the
    env's step Functions, the SQP prelude, sqp.c, the rollout prelude, rollout.c."""
    from worker.empc.env import model_step_function, plant_step_function

    scenario, mpc = config.scenario, config.mpc
    stage, track = stage_functions(
        scenario,
        mpc,
        vehicle_model_parameters(scenario.vehicle),
        prefix="empc_sqp",
        structured=True,
    )
    steps = [
        plant_step_function(config),
        model_step_function(config),
        plant_step_function(config, nominal=True),
    ]
    casadi_source = generate_source([stage, track, *steps], MODULE_NAME)
    prelude = [
        *sqp_prelude(stage, track, mpc.horizon, C_CONSTANTS),
        "/* --- rollout prelude written by worker/empc/rollout.py --- */",
        f"#define EMPC_ROLLOUT_SZ_ARG {max(f.sz_arg() for f in steps)}",
        f"#define EMPC_ROLLOUT_SZ_RES {max(f.sz_res() for f in steps)}",
        f"#define EMPC_ROLLOUT_SZ_IW {max(f.sz_iw() for f in steps)}",
        f"#define EMPC_ROLLOUT_SZ_W {max(f.sz_w() for f in steps)}",
    ]
    return "\n".join(
        [casadi_source, *prelude, "", DRIVER_SOURCE.read_text(), "", ROLLOUT_SOURCE.read_text()]
    )


@dataclass(frozen=True)
class Snapshot:
    """An env state the C rollout starts from (``data``: rollout.c's SN_* layout; a copy, never
    a view of the env)."""

    data: np.ndarray
    config: RunConfig

    @property
    def step_index(self) -> int:
        return int(self.data[_Layout(self.config.mpc.horizon).step_index])

    @property
    def done(self) -> bool:
        return bool(self.data[_Layout(self.config.mpc.horizon).done])


@dataclass(frozen=True)
class _Layout:
    """Indices of the snapshot's parts (rollout.c's SN_*) for horizon p."""

    p: int

    x = slice(0, STATE_SIZE)
    x_bar = slice(STATE_SIZE, 2 * STATE_SIZE)
    u_prev = slice(2 * STATE_SIZE, 2 * STATE_SIZE + INPUT_SIZE)

    @property
    def plan_U(self) -> slice:
        start = self.u_prev.stop
        return slice(start, start + INPUT_SIZE * self.p)

    @property
    def plan_X(self) -> slice:
        start = self.plan_U.stop
        return slice(start, start + STATE_SIZE * (self.p + 1))

    @property
    def error(self) -> int:
        return self.plan_X.stop

    @property
    def steps_since_event(self) -> int:
        return self.error + 1

    @property
    def step_index(self) -> int:
        return self.error + 2

    @property
    def done(self) -> int:
        return self.error + 3

    @property
    def mpc_solves(self) -> int:
        return self.error + 4

    @property
    def solver_failures(self) -> int:
        return self.error + 5

    @property
    def sqp(self) -> int:
        return self.error + 6


@dataclass(frozen=True)
class RolloutResult:
    """``costs[i]``: -reward of step i; ``actions[i]``: the executed trigger (forced first
    solve and guard included); ``final``: the snapshot after the last step; ``simulated_steps``:
    every env step simulated, lookahead branches included."""

    costs: np.ndarray
    actions: np.ndarray
    final: Snapshot
    simulated_steps: int

    @property
    def cost(self) -> float:
        """The summed cost, in step order."""
        total = 0.0
        for value in self.costs.tolist():
            total += value
        return total


@dataclass(frozen=True)
class Decision:
    """A rule's choice at a snapshot; for a lookahead the two cost-to-go values it compared."""

    action: int
    skip_cost: float
    solve_cost: float
    simulated_steps: int


class RolloutEngine:
    """The compiled rollout of one config (its library, problem data and IPOPT fallback)."""

    def __init__(self, config: RunConfig) -> None:
        self.config = config
        self.horizon = config.mpc.horizon
        self.layout = _Layout(self.horizon)
        # A private NMPC: the problem data the SQP reads, and the IPOPT fallback.
        self._nmpc = NMPC(config.scenario, config.mpc)
        compiled = self._nmpc._compiled
        if compiled is None:
            raise CompilationUnavailable(
                f"the C rollout needs the compiled SQP ({self._nmpc.backend_note})"
            )
        self._compiled_sqp = compiled
        library = compile_source(generate_rollout_source(config), MODULE_NAME)
        try:
            self._lib = _load(library)
        except (OSError, AttributeError) as error:
            raise CompilationUnavailable(f"loading {library.name} failed: {error}") from error
        self.library = library
        sizes = np.zeros(6, dtype=np.int32)
        self._lib.empc_rollout_layout(sizes.ctypes.data)
        self.snapshot_size, problem_size, rule_size, sqp_index = (int(v) for v in sizes[:4])
        if (
            problem_size != ctypes.sizeof(_Problem)
            or rule_size != ctypes.sizeof(_Rule)
            or sqp_index != self.layout.sqp
            or self.snapshot_size != sqp_index + compiled._state.size
        ):
            raise CompilationUnavailable(f"{library.name} does not match rollout.py's layout")
        sqp_sizes = np.zeros(6, dtype=np.int32)
        self._lib.empc_sqp_layout(sqp_sizes.ctypes.data)
        self._settings = compiled._settings.copy()
        self._work = np.zeros(int(sqp_sizes[5]))
        self._fallback = _FALLBACK(self._ipopt_fallback)
        self._callback_error: BaseException | None = None
        self.fallback_solves = 0  # solves whose SQP attempts failed (NMPC.solve ran in Python)
        self.fallback_time_s = 0.0  # wall time of those solves
        scenario, guard = config.scenario, config.guard
        self._problem = _Problem(
            settings=self._settings.ctypes.data,
            work=self._work.ctypes.data,
            fallback=ctypes.cast(self._fallback, ctypes.c_void_p),
            dt=float(scenario.dt_s),
            rho_c=float(config.rho_c),
            divergence_threshold=float(scenario.divergence_threshold_m2),
            divergence_penalty=float(scenario.divergence_penalty),
            q_tracking=float(config.mpc.q_tracking),
            guard_max_error=float(guard.max_tracking_error_m or 0.0),
            has_guard_error=int(guard.max_tracking_error_m is not None),
            guard_max_steps=int(guard.max_steps_since_event or 0),
            steps_per_episode=scenario.steps_per_episode,
            max_iterations=config.mpc.max_iterations,
            stale_model=int(scenario.stale_prediction == "model"),
        )
        self._problem_address = ctypes.addressof(self._problem)
        self._lock = threading.Lock()  # one call at a time: the SQP workspace is shared

    def _ipopt_fallback(
        self, x0: int, u_prev: int, shift: int, state: int, plan_U: int, plan_X: int
    ) -> int:
        """The callback: an exception cannot cross the C frames, so it is kept and raised when
        the C call returns (``_check_callback``); the C sees a failed solve meanwhile."""
        try:
            return self._fallback_solve(x0, u_prev, shift, state, plan_U, plan_X)
        except BaseException as error:
            self._callback_error = error
            return 0

    def _check_callback(self) -> None:
        error, self._callback_error = self._callback_error, None
        if error is not None:
            raise RuntimeError("the IPOPT fallback failed inside a C rollout") from error

    def _fallback_solve(
        self, x0: int, u_prev: int, shift: int, state: int, plan_U: int, plan_X: int
    ) -> int:
        """Both SQP attempts failed in C: ``NMPC.solve`` from the same warm-start memory (the SQP
        again, identical, then IPOPT), as the env's solve; 1 when solved."""
        self.fallback_solves += 1
        started = time.perf_counter()
        compiled = self._compiled_sqp
        sqp_state = _doubles(state, compiled._state.size)
        compiled._state[:] = sqp_state
        solution = self._nmpc.solve(
            _doubles(x0, STATE_SIZE).copy(), _doubles(u_prev, INPUT_SIZE).copy(), shift=shift
        )
        sqp_state[:] = compiled._state
        self.fallback_time_s += time.perf_counter() - started
        if not solution.success:
            return 0
        _doubles(plan_U, INPUT_SIZE * self.horizon)[:] = solution.U.reshape(-1)
        _doubles(plan_X, STATE_SIZE * (self.horizon + 1))[:] = solution.X.reshape(-1)
        return 1

    # --- snapshots ----------------------------------------------------------------------------

    def snapshot(self, env: EventTriggeredMPCEnv, *, measured: bool = False) -> Snapshot:
        """A copy of ``env``'s state; ``measured``: start from the measured state (what a
        nominal model can start from under measurement noise), else the true state, which
        needs exact measurements."""
        if env.nmpc._compiled is None:
            raise CompilationUnavailable("the C rollout needs the env's compiled SQP")
        if env.config.mpc.horizon != self.horizon:
            raise ValueError("env: its MPC horizon differs from the rollout's config")
        if not measured and env.config.scenario.measurement_noise_std is not None:
            raise ValueError(
                "scenario.measurement_noise_std: the plant rollout simulates exact measurements"
            )
        layout = self.layout
        data = np.empty(self.snapshot_size)
        data[layout.x] = env._x_hat if measured else env._x
        data[layout.x_bar] = env._x_bar
        data[layout.u_prev] = env._u_prev
        data[layout.plan_U] = env._plan_U.reshape(-1)
        data[layout.plan_X] = env._plan_X.reshape(-1)
        data[layout.error] = env._measured_error if measured else env._error
        data[layout.steps_since_event] = env._steps_since_event
        data[layout.step_index] = env._step_index
        data[layout.done] = float(env._done)
        data[layout.mpc_solves] = env.mpc_solves
        data[layout.solver_failures] = env.solver_failures
        data[layout.sqp :] = env.nmpc._compiled._state
        data.flags.writeable = False
        return Snapshot(data, self.config)

    def restore(self, env: EventTriggeredMPCEnv, snapshot: Snapshot) -> None:
        """Put ``snapshot`` into ``env`` (an env of the same config without measurement noise):
        its next step is the rollout's next step (wall-time counters are left alone)."""
        if env.nmpc._compiled is None:
            raise CompilationUnavailable("restoring needs the env's compiled SQP")
        if env.config.scenario.measurement_noise_std is not None:
            raise ValueError("scenario.measurement_noise_std: restore needs exact measurements")
        layout, data, p = self.layout, snapshot.data, self.horizon
        env._x = data[layout.x].copy()
        env._x_bar = data[layout.x_bar].copy()
        env._u_prev = data[layout.u_prev].copy()
        env._plan_U = data[layout.plan_U].reshape(p, INPUT_SIZE).copy()
        env._plan_X = data[layout.plan_X].reshape(p + 1, STATE_SIZE).copy()
        env._error = float(data[layout.error])
        env._steps_since_event = int(data[layout.steps_since_event])
        env._step_index = int(data[layout.step_index])
        env._done = bool(data[layout.done])
        env.mpc_solves = int(data[layout.mpc_solves])
        env.solver_failures = int(data[layout.solver_failures])
        env.nmpc._compiled._state[:] = data[layout.sqp :]
        env._measure()

    # --- rollouts -----------------------------------------------------------------------------

    def compile_rule(self, rule: Rule) -> CompiledRule:
        """``rule`` in rollout.c's form, with a fresh branch cache when it has a lookahead."""
        rows: list[_Rule] = []
        index = _flatten(rule, rows)
        table = (_Rule * len(rows))(*rows)
        cache = None
        if any(row.kind == _LOOKAHEAD for row in rows):
            size = self._lib.empc_rollout_cache_size(self._problem_address, len(rows))
            cache = np.zeros(int(size))
        return CompiledRule(rule, table, index, cache)

    def _compiled(self, rule: Rule | CompiledRule) -> CompiledRule:
        return rule if isinstance(rule, CompiledRule) else self.compile_rule(rule)

    def rollout(
        self,
        snapshot: Snapshot,
        rule_or_actions: Rule | CompiledRule | np.ndarray | list[int],
        steps: int,
        *,
        model: Model = "plant",
    ) -> RolloutResult:
        """Up to ``steps`` env steps from ``snapshot`` (fewer when the episode ends) under a
        rule or a given action sequence (0/1, at least ``steps`` long)."""
        if model not in MODELS:
            raise ValueError(f"model: {model!r} is not one of {', '.join(MODELS)}")
        if steps < 0:
            raise ValueError("steps: must be >= 0")
        state = np.array(snapshot.data, copy=True)
        actions: np.ndarray | None = None
        if isinstance(rule_or_actions, (np.ndarray, list, tuple)):
            actions = np.ascontiguousarray(rule_or_actions, dtype=np.int32).reshape(-1)
            if actions.size < steps or not np.isin(actions, (0, 1)).all():
                raise ValueError(f"actions: need {steps} actions of 0 or 1")
            compiled = self.compile_rule(Never())
        else:
            compiled = self._compiled(rule_or_actions)
        costs = np.zeros(steps)
        executed = np.zeros(steps, dtype=np.int32)
        simulated = ctypes.c_long(0)
        with self._lock:
            taken = self._lib.empc_rollout_run(
                self._problem_address,
                state.ctypes.data,
                compiled.table,
                compiled.index,
                None if actions is None else actions.ctypes.data,
                steps,
                int(model == "nominal"),
                costs.ctypes.data,
                executed.ctypes.data,
                ctypes.byref(simulated),
                compiled.cache_address,
            )
            self._check_callback()
        state.flags.writeable = False
        return RolloutResult(
            costs[:taken], executed[:taken], Snapshot(state, self.config), int(simulated.value)
        )

    def decide(
        self, snapshot: Snapshot, rule: Rule | CompiledRule, *, model: Model = "plant"
    ) -> Decision:
        """What ``rule`` chooses at ``snapshot`` (unchanged); a lookahead also reports the
        cost-to-go of skipping and of solving (NaN for other rules)."""
        compiled = self._compiled(rule)
        values = np.full(2, np.nan)
        simulated = ctypes.c_long(0)
        state = np.ascontiguousarray(snapshot.data)
        with self._lock:
            action = self._lib.empc_rollout_decide(
                self._problem_address,
                state.ctypes.data,
                compiled.table,
                compiled.index,
                int(model == "nominal"),
                values.ctypes.data,
                ctypes.byref(simulated),
                compiled.cache_address,
            )
            self._check_callback()
        return Decision(int(action), float(values[0]), float(values[1]), int(simulated.value))


_libraries: dict[str, ctypes.CDLL] = {}
_engines: dict[str, RolloutEngine] = {}
_load_lock = threading.Lock()


def _load(library: Path) -> ctypes.CDLL:
    with _load_lock:
        key = str(library)
        if key not in _libraries:
            loaded = ctypes.CDLL(key)
            loaded.empc_rollout_layout.argtypes = [ctypes.c_void_p]
            loaded.empc_rollout_layout.restype = ctypes.c_int
            loaded.empc_sqp_layout.argtypes = [ctypes.c_void_p]
            loaded.empc_sqp_layout.restype = ctypes.c_int
            loaded.empc_rollout_run.argtypes = [
                ctypes.c_void_p,
                ctypes.c_void_p,
                ctypes.c_void_p,
                ctypes.c_int,
                ctypes.c_void_p,
                ctypes.c_int,
                ctypes.c_int,
                ctypes.c_void_p,
                ctypes.c_void_p,
                ctypes.POINTER(ctypes.c_long),
                ctypes.c_void_p,
            ]
            loaded.empc_rollout_run.restype = ctypes.c_int
            loaded.empc_rollout_cache_size.argtypes = [ctypes.c_void_p, ctypes.c_int]
            loaded.empc_rollout_cache_size.restype = ctypes.c_long
            loaded.empc_rollout_decide.argtypes = [
                ctypes.c_void_p,
                ctypes.c_void_p,
                ctypes.c_void_p,
                ctypes.c_int,
                ctypes.c_int,
                ctypes.c_void_p,
                ctypes.POINTER(ctypes.c_long),
                ctypes.c_void_p,
            ]
            loaded.empc_rollout_decide.restype = ctypes.c_int
            _libraries[key] = loaded
        return _libraries[key]


def engine_for(config: RunConfig) -> RolloutEngine:
    """The (cached) rollout engine of ``config``: one per distinct config in a process."""
    key = config.model_dump_json()
    with _load_lock:
        engine = _engines.get(key)
    if engine is None:
        engine = RolloutEngine(config)
        with _load_lock:
            engine = _engines.setdefault(key, engine)
    return engine


def snapshot(env: EventTriggeredMPCEnv, *, measured: bool = False) -> Snapshot:
    """A copy of ``env``'s state to roll out from (see ``RolloutEngine.snapshot``)."""
    return engine_for(env.config).snapshot(env, measured=measured)


def restore(env: EventTriggeredMPCEnv, state: Snapshot) -> None:
    """Put a snapshot back into an env of its config (see ``RolloutEngine.restore``)."""
    engine_for(state.config).restore(env, state)


def rollout(
    state: Snapshot,
    rule_or_actions: Rule | CompiledRule | np.ndarray | list[int],
    steps: int,
    *,
    model: Model = "plant",
) -> RolloutResult:
    """``steps`` env steps from ``state`` in C: costs, executed actions, final snapshot."""
    return engine_for(state.config).rollout(state, rule_or_actions, steps, model=model)


def rule_from_config(config: RunConfig) -> Rule:
    """The rollout rule of a baseline config (always, periodic, threshold)."""
    from worker.config.algorithms import PeriodicHyperparameters, ThresholdHyperparameters

    hyperparameters = config.typed_hyperparameters()
    if config.algorithm == "always":
        return Always()
    if config.algorithm == "periodic":
        assert isinstance(hyperparameters, PeriodicHyperparameters)
        return Period(hyperparameters.period_steps)
    if config.algorithm == "threshold":
        assert isinstance(hyperparameters, ThresholdHyperparameters)
        return Threshold(
            hyperparameters.variant, hyperparameters.threshold, hyperparameters.max_steps
        )
    raise ValueError(f"algorithm: {config.algorithm!r} has no rollout rule")
