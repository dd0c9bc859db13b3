"""NMPC solve time and closed-loop cost against a reference-code-like baseline; env throughput.

    .venv/bin/python bench/nmpc_bench.py              # writes docs/bench/nmpc.md
    .venv/bin/python bench/nmpc_bench.py --no-write   # print only

1. One time-triggered closed-loop episode (P = 50 m, 100 steps) driven by the project's NMPC
   (compiled Gauss-Newton SQP, warm-started). At every state of that episode the baseline also
   solves the same problem the way the reference code does: build the problem and an IPOPT solver
   from scratch and start from the fixed guess (zero input, model rollout from the paper's x0).
   Both are timed per solve (median, p95), on exactly the same states.
2. Closed-loop E_mpc of three controllers on their own episodes: the project's NMPC, IPOPT on
   the same problem built once and warm-started, and the rebuilt-every-time baseline.
3. Environment steps per second when not triggering (the agent's a = 0 steps: plant, prediction,
   reward; measured after each episode's forced first solve, episodes restarted on divergence).
4. Time to build an NMPC with an empty compile cache (C code generation + gcc) and with it filled.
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
from machine import machine_info

from worker.config import PAPER_INITIAL_STATE, RunConfig
from worker.empc import codegen
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.nmpc import (
    NMPC,
    _build_functions,
    build_ipopt_solver,
    ipopt_bounds,
)
from worker.empc.plant import Plant
from worker.empc.vehicle import INPUT_SIZE, MPC_MODEL_PARAMETERS, STATE_SIZE

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "docs" / "bench" / "nmpc.md"
MEDIAN_TARGET_MS = 0.4
SPEEDUP_TARGET = 200.0
COST_TOLERANCE = 0.01  # closed-loop E_mpc within 1 % of IPOPT on the same problem
ENV_TARGET_STEPS_PER_S = 20_000.0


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
        functions = _build_functions(self.config.scenario, self.config.mpc, MPC_MODEL_PARAMETERS)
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
    s, m = config.scenario, config.mpc
    error = x[2] - s.path_amplitude_m * np.sin(2 * np.pi * x[0] / s.path_period_m)
    return float(m.q_tracking * error**2 + m.q_torque * u[0] ** 2 + m.q_steering * u[1] ** 2)


def closed_loop(
    config: RunConfig, input_law: InputLaw, shadow: Callable[[np.ndarray], float] | None = None
) -> EpisodeRun:
    """A time-triggered episode under ``input_law``; ``shadow`` is timed on the same states."""
    plant = Plant(config.scenario.dt_s)
    x = np.array(config.scenario.initial_state, dtype=float)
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


def env_steps_per_second(config: RunConfig, episodes: int) -> tuple[float, int]:
    env = EventTriggeredMPCEnv(config)
    steps, seconds = 0, 0.0
    for episode in range(episodes):
        env.reset(seed=episode, options={"randomize": True})
        env.step(1)  # the forced first solve, not timed
        done = False
        started = time.perf_counter()
        while not done:
            _, _, terminated, truncated, _ = env.step(0)
            done = terminated or truncated
            steps += 1
        seconds += time.perf_counter() - started
    return steps / seconds, steps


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
class BenchResults:
    repeats: int
    ours: list[float]  # s per solve over the repeated episodes
    paired: EpisodeRun  # ours, interleaved with the baseline on the same states
    ipopt: EpisodeRun
    baseline: EpisodeRun
    same_states: bool
    env_steps_per_s: float
    env_steps: int
    cold_build_s: float
    warm_build_s: float


def run(repeats: int, env_episodes: int) -> BenchResults:
    config = RunConfig(algorithm="always")
    ours = NMPC(config.scenario, config.mpc)
    ipopt = NMPC(config.scenario, config.mpc, method="ipopt", ipopt_fallback=False)
    baseline = RebuiltIpoptController(config)

    def law(nmpc: NMPC) -> InputLaw:
        def first_input(x: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, float, bool]:
            solution = nmpc.solve(x, u_prev)
            return solution.U[0], solution.solve_time_s, solution.success

        return first_input

    def baseline_law(x: np.ndarray, u_prev: np.ndarray) -> tuple[np.ndarray, float, bool]:
        U, seconds, ok = baseline.solve(x)
        return U[0], seconds, ok

    # Our solver's timing: several repeats of the same episode (the machine is noisy).
    repeated = []
    for _ in range(repeats):
        ours.reset()
        repeated.append(closed_loop(config, law(ours)))
    ours.reset()
    paired = closed_loop(config, law(ours), shadow=lambda x: baseline.solve(x)[1])
    steps_per_s, env_steps = env_steps_per_second(config, env_episodes)
    cold_build_s, warm_build_s = build_times(config)
    return BenchResults(
        repeats=repeats,
        ours=[t for episode in repeated for t in episode.times],
        paired=paired,
        ipopt=closed_loop(config, law(ipopt)),
        baseline=closed_loop(config, baseline_law),
        # A deterministic solver visits exactly the paired states in every repeat, so the clean
        # repeats and the baseline are timed on the same problems.
        same_states=all(np.array_equal(e.states, paired.states) for e in repeated),
        env_steps_per_s=steps_per_s,
        env_steps=env_steps,
        cold_build_s=cold_build_s,
        warm_build_s=warm_build_s,
    )


def verdict(ok: bool) -> str:
    return "met" if ok else "**missed**"


def report(results: BenchResults, machine: str, load_after: str) -> str:
    ours, paired, base = results.ours, results.paired.times, results.paired.shadow_times
    ipopt_times = results.ipopt.times
    ours_median = statistics.median(ours) * 1e3
    paired_median = statistics.median(paired) * 1e3
    base_median = statistics.median(base) * 1e3
    ratio = base_median / ours_median
    ours_E, ipopt_E, base_E = results.paired.E_mpc, results.ipopt.E_mpc, results.baseline.E_mpc
    cost_gap = abs(ours_E - ipopt_E) / ipopt_E
    states_note = (
        "every repeated episode visited exactly the states the baseline was timed on."
        if results.same_states
        else "**the repeated episodes left the paired states** (ratio not comparable)."
    )
    lines = [
        "# NMPC benchmark",
        "",
        "Generated by `bench/nmpc_bench.py` (do not edit by hand; rerun it).",
        "",
        f"Machine: {machine}; {compiler_version()}; load average at the end {load_after}.",
        "The machine was shared with other engineers' jobs while this ran: medians are the",
        "robust figure, p95 shows the noise.",
        "",
        "Scenario: paper defaults (P = 50 m, horizon 5, RK4 with 4 sub-steps, dt = 0.2 s,",
        "100 steps), triggering at every step.",
        "",
        "## Solve time per MPC solve",
        "",
        "| solver | solves | median (ms) | p95 (ms) |",
        "|---|---|---|---|",
        f"| this project: compiled Gauss-Newton SQP, warm start ({results.repeats} episodes) "
        f"| {len(ours)} | {ours_median:.3f} | {percentile_ms(ours, 95):.3f} |",
        f"| this project, interleaved with the baseline (cold caches) | {len(paired)} "
        f"| {paired_median:.3f} | {percentile_ms(paired, 95):.3f} |",
        f"| IPOPT, same problem built once, warm start | {len(ipopt_times)} "
        f"| {statistics.median(ipopt_times) * 1e3:.3f} | {percentile_ms(ipopt_times, 95):.3f} |",
        f"| baseline: rebuilt with IPOPT per solve, fixed guess | {len(base)} "
        f"| {base_median:.3f} | {percentile_ms(base, 95):.3f} |",
        "",
        f"- Median speed-up over the baseline: **{ratio:.0f}x** (target >= "
        f"{SPEEDUP_TARGET:.0f}x: {verdict(ratio >= SPEEDUP_TARGET)}); "
        f"{base_median / paired_median:.0f}x against the interleaved run.",
        f"- Same states: {states_note}",
        f"- Median solve time: **{ours_median:.3f} ms** (target <= {MEDIAN_TARGET_MS} ms: "
        f"{verdict(ours_median <= MEDIAN_TARGET_MS)}).",
        "",
        "## Closed-loop cost (E_mpc, one episode each)",
        "",
        "| controller | E_mpc | solver failures |",
        "|---|---|---|",
        f"| this project | {ours_E:.6f} | {results.paired.failures} |",
        f"| IPOPT, same problem | {ipopt_E:.6f} | {results.ipopt.failures} |",
        f"| baseline (rebuilt IPOPT) | {base_E:.6f} | {results.baseline.failures} |",
        "",
        f"- Relative gap to IPOPT: {cost_gap:.2e} (target <= {COST_TOLERANCE:.0%}: "
        f"{verdict(cost_gap <= COST_TOLERANCE)}).",
        "- Table I reports E_mpc 0.055-0.058 for agents that trigger at almost every step.",
        "",
        "## Environment",
        "",
        f"- Steps per second without triggering: **{results.env_steps_per_s:,.0f}** over "
        f"{results.env_steps} steps (target >= {ENV_TARGET_STEPS_PER_S:,.0f}: "
        f"{verdict(results.env_steps_per_s >= ENV_TARGET_STEPS_PER_S)}).",
        f"- Building an NMPC: {results.cold_build_s:.2f} s with an empty compile cache "
        f"(code generation + gcc), {results.warm_build_s:.3f} s with the cache filled.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="Timed episodes of our solver.")
    parser.add_argument("--env-episodes", type=int, default=300, help="Episodes for env steps/s.")
    parser.add_argument("--no-write", action="store_true", help="Print, do not write the doc.")
    args = parser.parse_args(argv)
    machine = machine_info()
    results = run(args.repeats, args.env_episodes)
    load_after = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    text = report(results, machine, load_after)
    print(text)
    if not args.no_write:
        OUTPUT.parent.mkdir(parents=True, exist_ok=True)
        temporary = OUTPUT.with_suffix(".md.tmp")
        temporary.write_text(text)
        temporary.replace(OUTPUT)  # never a half-written doc
        print(f"wrote {OUTPUT.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
