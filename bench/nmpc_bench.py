"""NMPC solve time and closed-loop cost against IPOPT and a reference-code-like baseline.

    .venv/bin/python bench/nmpc_bench.py              # writes docs/bench/nmpc.md
    .venv/bin/python bench/nmpc_bench.py --no-write   # print only

All in one run, side by side, on the same machine (issue #18, "MPC at the hardware limit"):

1. One time-triggered closed-loop episode (P = 50 m, 100 steps) driven by the project's NMPC
   (the whole Gauss-Newton SQP compiled: one C call per solve, warm-started). At every state of
   that episode the baseline also solves the same problem the way the reference code does: build
   the problem and an IPOPT solver from scratch and start from the fixed guess (zero input, model
   rollout from the paper's x0). Both are timed per solve (median, p95), on the same states.
2. The same episode with the Python SQP (the previous solver, kept as the reference and the
   fallback without a compiler) and with IPOPT built once and warm-started.
3. Closed-loop E_mpc of the compiled SQP, the Python SQP, IPOPT and the baseline on the paper
   episode, and of the compiled SQP against IPOPT on randomised starts.
4. Environment steps per second when not triggering (the agent's a = 0 steps: plant, prediction,
   reward; measured after each episode's forced first solve, episodes restarted on divergence)
   and when triggering at every step (a solve per step), each the median of timed blocks.
5. Time to build an NMPC with an empty compile cache (C code generation + gcc) and with it filled.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from machine import machine_info, write_doc

from worker.config import PAPER_INITIAL_STATE, RunConfig
from worker.config.paths import SinePath
from worker.empc import codegen
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.mpc_problem import build_functions, build_ipopt_solver, ipopt_bounds
from worker.empc.nmpc import NMPC
from worker.empc.plant import Plant
from worker.empc.vehicle import INPUT_SIZE, MPC_MODEL_PARAMETERS, STATE_SIZE

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "docs" / "bench" / "nmpc.md"
MEDIAN_TARGET_MS = 0.1
MEDIAN_STRETCH_MS = 0.05
SPEEDUP_TARGET = 1000.0  # over the rebuilt-IPOPT baseline
IPOPT_SPEEDUP_TARGET = 70.0  # over IPOPT built once
COST_TOLERANCE = 1e-6  # closed-loop E_mpc equal to IPOPT's on the same problem (relative)
# IPOPT converged tightly. Its defaults (tol 1e-8, bounds relaxed by 1e-8) stop a little short of
# the optimum (in the case examined, a bound-active steering input 4e-8 rad inside its bound),
# which shows in E_mpc of episodes that track almost perfectly; this reference is what "equal to
# IPOPT" is measured against (the timing uses IPOPT's defaults, the faster setting).
REFERENCE_IPOPT_OPTIONS = {"ipopt.tol": 1e-12, "ipopt.bound_relax_factor": 0.0}
ENV_TARGET_STEPS_PER_S = 50_000.0  # untriggered steps
TRIGGERED_TARGET_STEPS_PER_S = 5_000.0  # always-triggering steps


class RebuiltIpoptController:
    """The reference code's way: a new problem and IPOPT solver per trigger, fixed initial guess."""

    def __init__(self, config: RunConfig) -> None:
        self.config = config
        mpc = config.mpc
        self.horizon = mpc.horizon
        self.bound = np.array([mpc.torque_bound_nm, mpc.steering_bound_rad])
        self.lower = np.tile(-self.bound, self.horizon)
        self.upper = np.tile(self.bound, self.horizon)
        self.no_rate = np.array([np.inf, np.inf])
        # The reference code computes its guess once, from the paper's x0 with zero inputs.
        helper = NMPC(config.scenario, mpc)
        fixed = helper.rollout(np.array(PAPER_INITIAL_STATE), np.zeros((self.horizon, INPUT_SIZE)))
        self.guess = np.concatenate([np.zeros(INPUT_SIZE * self.horizon), fixed[1:].reshape(-1)])

    def solve(self, x0: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """(U, wall time, success), everything rebuilt inside the timed region."""
        started = time.perf_counter()
        functions = build_functions(self.config.scenario, self.config.mpc, MPC_MODEL_PARAMETERS)
        solver = build_ipopt_solver(
            functions, self.horizon, self.no_rate, self.config.mpc.max_iterations
        )
        lbx, ubx, lbg, ubg = ipopt_bounds(self.horizon, self.lower, self.upper, self.no_rate)
        result = solver(
            x0=self.guess,
            p=np.concatenate([x0, np.zeros(INPUT_SIZE)]),
            lbx=lbx,
            ubx=ubx,
            lbg=lbg,
            ubg=ubg,
        )
        elapsed = time.perf_counter() - started
        U = np.asarray(result["x"]).reshape(-1)[: INPUT_SIZE * self.horizon]
        success = bool(solver.stats().get("success", False))
        return (
            np.clip(U, self.lower, self.upper).reshape(self.horizon, INPUT_SIZE),
            elapsed,
            success,
        )


InputLaw = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, float, bool]]


@dataclass
class EpisodeRun:
    times: list[float]  # s per solve
    shadow_times: list[float]  # s per shadow solve on the same states
    E_mpc: float
    failures: int
    states: np.ndarray  # (steps, 6) states the controller solved from


def stage_cost(config: RunConfig, x: np.ndarray, u: np.ndarray) -> float:
    path, m = config.scenario.path, config.mpc
    assert isinstance(path, SinePath), "the benchmark follows the paper's sine path"
    error = x[2] - path.amplitude_m * np.sin(2 * np.pi * x[0] / path.period_m)
    return float(m.q_tracking * error**2 + m.q_torque * u[0] ** 2 + m.q_steering * u[1] ** 2)


def closed_loop(
    config: RunConfig,
    input_law: InputLaw,
    shadow: Callable[[np.ndarray], float] | None = None,
    x0: np.ndarray | None = None,
) -> EpisodeRun:
    """A time-triggered episode under ``input_law``; ``shadow`` is timed on the same states."""
    plant = Plant(config.scenario.dt_s)
    x = np.array(config.scenario.initial_state if x0 is None else x0, dtype=float)
    u_prev = np.zeros(INPUT_SIZE)
    run = EpisodeRun([], [], 0.0, 0, np.zeros((0, STATE_SIZE)))
    states = []
    for _ in range(config.scenario.steps_per_episode):
        states.append(x.copy())
        u, seconds, ok = input_law(x, u_prev)
        run.times.append(seconds)
        run.failures += not ok
        if shadow is not None:
            run.shadow_times.append(shadow(x))
        x = plant.step(x, u)
        run.E_mpc += stage_cost(config, x, u) * config.scenario.dt_s
        u_prev = u
    run.states = np.array(states)
    return run


def percentile_ms(values: list[float], q: float) -> float:
    return float(np.percentile(values, q) * 1e3)


@dataclass
class Throughput:
    """Steps per second, timed in blocks: the median block is the robust figure on a busy
    machine (a load spike slows one block, not the figure); the range shows the noise."""

    block_rates: list[float]
    steps: int

    @property
    def median(self) -> float:
        return statistics.median(self.block_rates)

    def describe(self) -> str:
        return (
            f"median of {len(self.block_rates)} blocks, {self.steps} steps in all; blocks "
            f"{min(self.block_rates):,.0f}-{max(self.block_rates):,.0f}"
        )


def _throughput(
    config: RunConfig, episodes: int, per_block: int, action: int, skip_first: bool
) -> Throughput:
    env = EventTriggeredMPCEnv(config)
    rates: list[float] = []
    total = 0
    for first in range(0, episodes, per_block):
        steps, seconds = 0, 0.0
        for episode in range(first, min(first + per_block, episodes)):
            env.reset(seed=episode, options={"randomize": True})
            if skip_first:
                env.step(1)  # the forced first solve, not timed
            done = False
            started = time.perf_counter()
            while not done:
                _, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
                steps += 1
            seconds += time.perf_counter() - started
        rates.append(steps / seconds)
        total += steps
    return Throughput(rates, total)


def env_steps_per_second(config: RunConfig, episodes: int) -> Throughput:
    """Untriggered steps (a = 0) after each episode's forced first solve; the episodes end when
    the coasting car diverges, so blocks of 20 episodes are timed together."""
    return _throughput(config, episodes, per_block=20, action=0, skip_first=True)


def triggered_steps_per_second(config: RunConfig, episodes: int) -> Throughput:
    """Steps of always-triggering episodes (one MPC solve per step), one block per episode."""
    return _throughput(config, episodes, per_block=1, action=1, skip_first=False)


def build_times(config: RunConfig) -> tuple[float, float]:
    """Seconds to build an NMPC with an empty compile cache, then with the cache filled."""
    previous = os.environ.get(codegen.CACHE_DIR_ENV)
    scratch = tempfile.mkdtemp(prefix="empc-bench-cache-")
    os.environ[codegen.CACHE_DIR_ENV] = scratch
    try:
        codegen._loaded.clear()
        started = time.perf_counter()
        NMPC(config.scenario, config.mpc)
        cold = time.perf_counter() - started
        codegen._loaded.clear()
        started = time.perf_counter()
        NMPC(config.scenario, config.mpc)
        warm = time.perf_counter() - started
    finally:
        if previous is None:
            os.environ.pop(codegen.CACHE_DIR_ENV, None)
        else:
            os.environ[codegen.CACHE_DIR_ENV] = previous
        codegen._loaded.clear()
        shutil.rmtree(scratch, ignore_errors=True)
    return cold, warm


def compiler_version() -> str:
    compiler = codegen.find_compiler()
    if compiler is None:
        return "no C compiler"
    first = subprocess.run([compiler, "--version"], capture_output=True, text=True, check=False)
    return first.stdout.splitlines()[0] if first.stdout else compiler


@dataclass
class RandomStarts:
    starts: int
    ours_E: list[float]
    python_E: list[float]
    ipopt_E: list[float]  # IPOPT with its default options
    reference_E: list[float]  # IPOPT converged tightly (REFERENCE_IPOPT_OPTIONS)
    ours_failures: int
    reference_failures: int
    worst_plan_gap: float = float("nan")  # first solve of the worst start: max |dU| / bound
    worst_cost_change: float = float("nan")  # (our objective - IPOPT's) / IPOPT's, same solve

    @staticmethod
    def gaps(a: list[float], b: list[float]) -> list[float]:
        return [abs(x - y) / y for x, y in zip(a, b, strict=True)]

    def worst(self, other: list[float]) -> float:
        return max(self.gaps(self.ours_E, other))

    def within(self, other: list[float], tolerance: float) -> int:
        return sum(gap <= tolerance for gap in self.gaps(self.ours_E, other))


@dataclass
class BenchResults:
    repeats: int
    backend: str
    ours: list[float]  # s per solve over the repeated episodes
    paired: EpisodeRun  # ours, interleaved with the baseline on the same states
    python_sqp: EpisodeRun
    python_repeats: list[float]
    ipopt: EpisodeRun
    baseline: EpisodeRun
    random: RandomStarts
    reference: EpisodeRun
    same_states: bool
    env: Throughput
    triggered: Throughput
    cold_build_s: float
    warm_build_s: float


def law(nmpc: NMPC) -> InputLaw:
    def first_input(x: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, float, bool]:
        solution = nmpc.solve(x, u_prev)
        return solution.U[0], solution.solve_time_s, solution.success

    return first_input


def random_starts(
    config: RunConfig, ours: NMPC, python_sqp: NMPC, ipopt: NMPC, reference: NMPC, starts: int
) -> RandomStarts:
    """E_mpc of our NMPC, the Python SQP, IPOPT (default options) and IPOPT converged tightly
    from the same randomised starts (the env's initial-state noise)."""
    rng = np.random.default_rng(2026)
    noise = np.asarray(config.scenario.initial_state_noise, dtype=float)
    result = RandomStarts(starts, [], [], [], [], 0, 0)
    starts_x0: list[np.ndarray] = []
    for _ in range(starts):
        x0 = np.asarray(config.scenario.initial_state, dtype=float) + rng.normal(0, 1, 6) * noise
        episodes = []
        for nmpc in (ours, python_sqp, ipopt, reference):
            nmpc.reset()
            episodes.append(closed_loop(config, law(nmpc), x0=x0))
        result.ours_E.append(episodes[0].E_mpc)
        result.python_E.append(episodes[1].E_mpc)
        result.ipopt_E.append(episodes[2].E_mpc)
        result.reference_E.append(episodes[3].E_mpc)
        result.ours_failures += episodes[0].failures
        result.reference_failures += episodes[3].failures
        starts_x0.append(x0)
    # Where our E_mpc is furthest from default IPOPT's: how far apart the first plans are.
    x0 = starts_x0[int(np.argmax(result.gaps(result.ours_E, result.ipopt_E)))]
    ours.reset()
    ipopt.reset()
    mine, theirs = ours.solve(x0, np.zeros(INPUT_SIZE)), ipopt.solve(x0, np.zeros(INPUT_SIZE))
    bound = np.array([config.mpc.torque_bound_nm, config.mpc.steering_bound_rad])
    result.worst_plan_gap = float(np.max(np.abs(mine.U - theirs.U) / bound))
    result.worst_cost_change = (mine.cost - theirs.cost) / theirs.cost
    return result


def run(repeats: int, env_episodes: int, starts: int) -> BenchResults:
    config = RunConfig(algorithm="always")
    ours = NMPC(config.scenario, config.mpc)
    python_sqp = NMPC(config.scenario, config.mpc, backend="python")
    ipopt = NMPC(config.scenario, config.mpc, method="ipopt", ipopt_fallback=False)
    reference = NMPC(
        config.scenario,
        config.mpc,
        method="ipopt",
        ipopt_fallback=False,
        ipopt_options=REFERENCE_IPOPT_OPTIONS,
    )
    baseline = RebuiltIpoptController(config)

    def baseline_law(x: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, float, bool]:
        U, seconds, ok = baseline.solve(x)
        return U[0], seconds, ok

    # Our solver's timing: several repeats of the same episode (the machine is noisy).
    repeated = []
    for _ in range(repeats):
        ours.reset()
        repeated.append(closed_loop(config, law(ours)))
    python_runs = []
    for _ in range(max(1, repeats // 2)):
        python_sqp.reset()
        python_runs.append(closed_loop(config, law(python_sqp)))
    ours.reset()
    paired = closed_loop(config, law(ours), shadow=lambda x: baseline.solve(x)[1])
    untriggered = env_steps_per_second(config, env_episodes)
    triggered = triggered_steps_per_second(config, max(10, 2 * repeats))
    cold_build_s, warm_build_s = build_times(config)
    return BenchResults(
        repeats=repeats,
        backend=f"{ours.backend} ({ours.backend_note})",
        ours=[t for episode in repeated for t in episode.times],
        paired=paired,
        python_sqp=python_runs[0],
        python_repeats=[t for episode in python_runs for t in episode.times],
        ipopt=closed_loop(config, law(ipopt)),
        baseline=closed_loop(config, baseline_law),
        random=random_starts(config, ours, python_sqp, ipopt, reference, starts),
        reference=closed_loop(config, law(reference)),
        # A deterministic solver visits exactly the paired states in every repeat, so the clean
        # repeats and the baseline are timed on the same problems.
        same_states=all(np.array_equal(e.states, paired.states) for e in repeated),
        env=untriggered,
        triggered=triggered,
        cold_build_s=cold_build_s,
        warm_build_s=warm_build_s,
    )


def reference_options() -> str:
    return ", ".join(
        f"{key.split('.', 1)[1]} {value:g}" for key, value in REFERENCE_IPOPT_OPTIONS.items()
    )


def verdict(value: float, target: float, *, at_most: bool) -> str:
    """``met`` or ``**missed** by x %`` (how far the value is from the target)."""
    if (value <= target) if at_most else (value >= target):
        return "met"
    if at_most:
        return f"**missed** by {value / target - 1:.0%} ({value:.3g} vs {target:.3g})"
    return f"**missed** by {1 - value / target:.0%} ({value:.3g} vs {target:.3g})"


def report(results: BenchResults, machine: str, load_after: str) -> str:
    ours, paired, base = results.ours, results.paired.times, results.paired.shadow_times
    ipopt_times, python_times = results.ipopt.times, results.python_repeats
    ours_median = statistics.median(ours) * 1e3
    paired_median = statistics.median(paired) * 1e3
    base_median = statistics.median(base) * 1e3
    ipopt_median = statistics.median(ipopt_times) * 1e3
    python_median = statistics.median(python_times) * 1e3
    ratio = base_median / ours_median
    ipopt_ratio = ipopt_median / ours_median
    ours_E, ipopt_E, base_E = results.paired.E_mpc, results.ipopt.E_mpc, results.baseline.E_mpc
    python_E, reference_E = results.python_sqp.E_mpc, results.reference.E_mpc
    cost_gap = abs(ours_E - reference_E) / reference_E
    random = results.random
    random_gap = random.worst(random.reference_E)
    python_within = sum(
        gap <= COST_TOLERANCE for gap in random.gaps(random.python_E, random.ipopt_E)
    )
    failures = results.paired.failures + random.ours_failures
    states_note = (
        "every repeated episode visited exactly the states the baseline was timed on."
        if results.same_states
        else "**the repeated episodes left the paired states** (ratio not comparable)."
    )
    stretch = verdict(ours_median, MEDIAN_STRETCH_MS, at_most=True)
    lines = [
        "# NMPC benchmark",
        "",
        "Generated by `bench/nmpc_bench.py` (do not edit by hand; rerun it).",
        "",
        f"Machine: {machine}; {compiler_version()}; load average at the end {load_after}.",
        "The machine was shared with other engineers' jobs while this ran (2 cores, load average",
        "above): medians are the robust figure, p95 shows the noise; on an idle machine every",
        "time is lower.",
        "",
        "Scenario: paper defaults (P = 50 m, horizon 5, RK4 with 4 sub-steps, dt = 0.2 s,",
        "100 steps), triggering at every step.",
        f"Solver of this project: {results.backend}.",
        "",
        "## Solve time per MPC solve",
        "",
        "| solver | solves | median (ms) | p95 (ms) |",
        "|---|---|---|---|",
        f"| this project: compiled Gauss-Newton SQP, one C call per solve, warm start "
        f"({results.repeats} episodes) | {len(ours)} | {ours_median:.4f} "
        f"| {percentile_ms(ours, 95):.4f} |",
        f"| this project, interleaved with the baseline (cold caches) | {len(paired)} "
        f"| {paired_median:.4f} | {percentile_ms(paired, 95):.4f} |",
        f"| Python Gauss-Newton SQP (previous solver; reference and fallback) "
        f"| {len(python_times)} | {python_median:.3f} | {percentile_ms(python_times, 95):.3f} |",
        f"| IPOPT, same problem built once, warm start | {len(ipopt_times)} "
        f"| {ipopt_median:.3f} | {percentile_ms(ipopt_times, 95):.3f} |",
        f"| baseline: rebuilt with IPOPT per solve, fixed guess | {len(base)} "
        f"| {base_median:.3f} | {percentile_ms(base, 95):.3f} |",
        "",
        f"- Median solve time: **{ours_median:.4f} ms** (target <= {MEDIAN_TARGET_MS} ms: "
        f"{verdict(ours_median, MEDIAN_TARGET_MS, at_most=True)}; stretch <= "
        f"{MEDIAN_STRETCH_MS} ms: {stretch}); {python_median / ours_median:.1f}x faster than "
        "the Python SQP.",
        f"- Median speed-up over the baseline: **{ratio:,.0f}x** (target >= "
        f"{SPEEDUP_TARGET:,.0f}x: {verdict(ratio, SPEEDUP_TARGET, at_most=False)}); "
        f"{base_median / paired_median:,.0f}x against the interleaved run.",
        f"- Median speed-up over IPOPT built once: **{ipopt_ratio:,.0f}x** (target >= "
        f"{IPOPT_SPEEDUP_TARGET:.0f}x: {verdict(ipopt_ratio, IPOPT_SPEEDUP_TARGET, at_most=False)}).",
        f"- Same states: {states_note}",
        "",
        "## Closed-loop cost (E_mpc)",
        "",
        "Paper episode:",
        "",
        "| controller | E_mpc | solver failures |",
        "|---|---|---|",
        f"| this project (compiled SQP) | {ours_E:.9f} | {results.paired.failures} |",
        f"| Python SQP | {python_E:.9f} | {results.python_sqp.failures} |",
        f"| IPOPT, same problem | {ipopt_E:.9f} | {results.ipopt.failures} |",
        f"| IPOPT, converged tightly | {reference_E:.9f} | {results.reference.failures} |",
        f"| baseline (rebuilt IPOPT) | {base_E:.9f} | {results.baseline.failures} |",
        "",
        f"- Relative gap to IPOPT converged tightly ({reference_options()}) on the paper "
        f"episode: {cost_gap:.2e} (target <= {COST_TOLERANCE:.0e}: "
        f"{verdict(cost_gap, COST_TOLERANCE, at_most=True)}); to IPOPT with its defaults "
        f"{abs(ours_E - ipopt_E) / ipopt_E:.2e}; to the Python SQP "
        f"{abs(ours_E - python_E) / python_E:.2e}.",
        f"- {random.starts} randomised starts (the env's initial-state noise), largest relative "
        f"E_mpc gap to tightly converged IPOPT: **{random_gap:.2e}** (target <= "
        f"{COST_TOLERANCE:.0e}: {verdict(random_gap, COST_TOLERANCE, at_most=True)}); to the "
        f"Python SQP {random.worst(random.python_E):.2e}; solver failures "
        f"{random.ours_failures} (tight IPOPT: {random.reference_failures}).",
        f"- Against IPOPT with its default options the largest gap on those starts is "
        f"{random.worst(random.ipopt_E):.2e} (within {COST_TOLERANCE:.0e} on "
        f"{random.within(random.ipopt_E, COST_TOLERANCE)} of {random.starts}; the Python SQP on "
        f"{python_within}): IPOPT's defaults (tol 1e-8, bounds relaxed by 1e-8) stop a little "
        "short of the optimum, and converged tightly it agrees (above). On the start "
        f"with the largest gap the first plans differ by {random.worst_plan_gap:.1e} of the "
        f"bounds and our objective is {'lower' if random.worst_cost_change < 0 else 'higher'} "
        f"by {abs(random.worst_cost_change):.1e} (relative); an episode that tracks almost "
        "perfectly turns such differences into a relative E_mpc gap above 1e-6.",
        f"- Solver failures of this project, paper episode and random starts: {failures} "
        f"(target 0: {'met' if failures == 0 else '**missed**'}).",
        "- Table I reports E_mpc 0.055-0.058 for agents that trigger at almost every step.",
        "",
        "## Environment",
        "",
        f"- Steps per second without triggering: **{results.env.median:,.0f}** "
        f"({results.env.describe()}; target >= {ENV_TARGET_STEPS_PER_S:,.0f}: "
        f"{verdict(results.env.median, ENV_TARGET_STEPS_PER_S, at_most=False)}).",
        f"- Steps per second triggering at every step: **{results.triggered.median:,.0f}** "
        f"({results.triggered.describe()}; target >= {TRIGGERED_TARGET_STEPS_PER_S:,.0f}: "
        f"{verdict(results.triggered.median, TRIGGERED_TARGET_STEPS_PER_S, at_most=False)}).",
        "- An untriggered step does no MPC work: its time is the plant's compiled RK4 (32 "
        "sub-steps) and the environment's Python bookkeeping (`worker/empc/env.py`: "
        "observation, info dict; both written to avoid per-step allocations, "
        "`tests/empc/test_env_fast_path.py` checks them bit for bit against the plain version).",
        f"- Building an NMPC: {results.cold_build_s:.2f} s with an empty compile cache "
        f"(code generation + gcc), {results.warm_build_s:.3f} s with the cache filled.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="Timed episodes of our solver.")
    parser.add_argument("--env-episodes", type=int, default=300, help="Episodes for env steps/s.")
    parser.add_argument("--starts", type=int, default=20, help="Randomised closed-loop starts.")
    parser.add_argument("--no-write", action="store_true", help="Print, do not write the doc.")
    args = parser.parse_args(argv)
    machine = machine_info()
    results = run(args.repeats, args.env_episodes, args.starts)
    load_after = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    text = report(results, machine, load_after)
    print(text)
    if not args.no_write:
        write_doc(OUTPUT, text, ROOT)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
