"""Closed-loop rollouts in C against the Python env, and the lookahead trigger's decision time.

    .venv/bin/python bench/rollout_bench.py              # writes docs/bench/rollout.md
    .venv/bin/python bench/rollout_bench.py --no-write   # print only

All in one run, on the same machine (issue 34, "Rollouts in C"; issue 29, lookahead triggers):

1. Env steps per second with solves (and without, for scale): whole episodes (x0 and validation starts, rho_c = 0.01)
   stepped in the Python env (`EventTriggeredMPCEnv.step` and the trigger policy's `act`) and
   rolled out in C (`worker.empc.rollout`) from the same reset state, alternating episode by
   episode, for always-triggering and for rho_c = 0.01's best rule (e^2 > 0.0025). Medians over
   the episodes; the C costs are checked equal to the env's on every episode.
2. Lookahead decisions (one pass, plant model, base e^2 > 0.0025, rollouts to the episode's end,
   rho_c = 0.01) over full episodes: ms per decision (median, mean, p95), decisions per second,
   simulated steps per decision and IPOPT fallbacks in the branches; also without the branch
   cache, with the nominal model, and one episode of the same lookahead done by stepping Python
   envs (restoring snapshots), which must take the same decisions.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from machine import machine_info, write_doc

from worker.config import RunConfig
from worker.empc import rollout as R
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.evaluation import start_states
from worker.empc.lookahead import LookaheadTrigger
from worker.empc.triggers import AlwaysTrigger, ThresholdTrigger, TriggerPolicy

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "docs" / "bench" / "rollout.md"
RHO_C = 0.01
BEST_THRESHOLD = 0.0025  # the calibrated rule at rho_c = 0.01 (docs/results.md)
SPEEDUP_TARGET = 10.0  # C rollout over the Python env, steps/s with solves
DECISION_TARGET_MS = 5.0  # one-pass lookahead decision over a full episode


class NeverTrigger:
    """Never asks for a solve (the env still solves at step 0)."""

    def reset(self) -> None:
        pass

    def act(self, observation: np.ndarray, info: dict[str, object]) -> int:
        return 0


@dataclass
class Paired:
    """Steps per second of the Python env and the C rollout, one entry per episode."""

    python: list[float] = field(default_factory=list)
    rollout: list[float] = field(default_factory=list)
    solves_per_step: list[float] = field(default_factory=list)
    largest_gap: float = 0.0

    def ratio(self) -> float:
        return statistics.median(self.rollout) / statistics.median(self.python)


def python_episode(
    env: EventTriggeredMPCEnv, policy: TriggerPolicy, start: np.ndarray
) -> tuple[float, list[float]]:
    observation, info = env.reset(options={"initial_state": start})
    policy.reset()
    costs: list[float] = []
    started = time.perf_counter()
    done = False
    while not done:
        observation, reward, terminated, truncated, info = env.step(policy.act(observation, info))
        costs.append(-reward)
        done = terminated or truncated
    return time.perf_counter() - started, costs


def steps_per_second(
    env: EventTriggeredMPCEnv,
    engine: R.RolloutEngine,
    rule: R.Rule,
    policy: TriggerPolicy,
    starts: np.ndarray,
    repeats: int,
) -> Paired:
    paired = Paired()
    compiled = engine.compile_rule(rule)
    for _ in range(repeats):
        for start in starts:
            elapsed, costs = python_episode(env, policy, start)
            paired.python.append(len(costs) / elapsed)
            env.reset(options={"initial_state": start})
            state = engine.snapshot(env)
            started = time.perf_counter()
            result = engine.rollout(state, compiled, env.steps_per_episode)
            elapsed = time.perf_counter() - started
            paired.rollout.append(len(result.costs) / elapsed)
            paired.solves_per_step.append(float(result.actions.mean()))
            gap = float(np.max(np.abs(result.costs - np.array(costs))))
            paired.largest_gap = max(paired.largest_gap, gap)
    return paired


@dataclass
class Decisions:
    times_ms: list[float] = field(default_factory=list)
    simulated: int = 0
    fallbacks: int = 0
    fallback_s: float = 0.0
    episodes: int = 0
    costs: list[float] = field(default_factory=list)

    @property
    def median_ms(self) -> float:
        return statistics.median(self.times_ms)

    def describe(self) -> str:
        times = np.array(self.times_ms)
        return (
            f"| {len(times)} | {self.median_ms:.3f} | {times.mean():.3f} | "
            f"{np.percentile(times, 95):.3f} | {1e3 / times.mean():,.0f} | "
            f"{self.simulated / len(times):.1f} | {self.fallbacks} | "
            f"{self.mean_without_fallbacks_ms:.3f} |"
        )

    @property
    def mean_without_fallbacks_ms(self) -> float:
        """Mean ms per decision with the IPOPT fallbacks' wall time taken out."""
        return (sum(self.times_ms) - self.fallback_s * 1e3) / len(self.times_ms)


def lookahead_decisions(
    env: EventTriggeredMPCEnv,
    engine: R.RolloutEngine,
    rule: R.Lookahead,
    starts: np.ndarray,
    *,
    reuse: bool = True,
) -> Decisions:
    """Full episodes of the lookahead; each decision timed (snapshot and C call)."""
    result = Decisions()
    for start in starts:
        policy = LookaheadTrigger(rule)
        policy.bind_env(env)
        observation, info = env.reset(options={"initial_state": start})
        fallbacks, fallback_s = engine.fallback_solves, engine.fallback_time_s
        total = 0.0
        done = False
        while not done:
            if reuse:
                action = policy.act(observation, info)
            elif env._step_index == 0:
                action = 1  # forced, no decision (as LookaheadTrigger.act)
            else:  # a fresh rule (empty branch cache) at every decision
                started = time.perf_counter()
                state = engine.snapshot(env, measured=rule.model == "nominal")
                decision = engine.decide(state, rule)
                policy.decision_times_s.append(time.perf_counter() - started)
                policy.simulated_steps += decision.simulated_steps
                action = decision.action
            observation, reward, terminated, truncated, info = env.step(action)
            total += -reward
            done = terminated or truncated
        result.times_ms += [t * 1e3 for t in policy.decision_times_s]
        result.simulated += policy.simulated_steps
        result.fallbacks += engine.fallback_solves - fallbacks
        result.fallback_s += engine.fallback_time_s - fallback_s
        result.episodes += 1
        result.costs.append(total)
    return result


def python_lookahead_episode(
    env: EventTriggeredMPCEnv,
    scratch: EventTriggeredMPCEnv,
    engine: R.RolloutEngine,
    start: np.ndarray,
) -> tuple[list[float], float]:
    """The same one-pass lookahead by stepping Python envs: each branch restores the snapshot
    into ``scratch`` and steps it to the episode's end. (ms per decision, episode cost)."""
    base = ThresholdTrigger("tracking_error", BEST_THRESHOLD)
    observation, info = env.reset(options={"initial_state": start})
    total = 0.0
    times_ms: list[float] = []
    done = False
    while not done:
        action = 1
        if env._step_index > 0:
            started = time.perf_counter()
            state = engine.snapshot(env)
            value = []
            for first in (0, 1):
                engine.restore(scratch, state)
                branch_observation, branch_info = observation, info
                to_go, branch_done, choice = 0.0, False, first
                while not branch_done:
                    branch_observation, reward, terminated, truncated, branch_info = scratch.step(
                        choice
                    )
                    to_go += -reward
                    branch_done = terminated or truncated
                    choice = base.act(branch_observation, branch_info)
                value.append(to_go)
            action = int(value[1] < value[0])
            times_ms.append((time.perf_counter() - started) * 1e3)
        observation, reward, terminated, truncated, info = env.step(action)
        total += -reward
        done = terminated or truncated
    return times_ms, total


def verdict(value: float, target: float, *, at_most: bool) -> str:
    met = value <= target if at_most else value >= target
    if met:
        return "met"
    if at_most:
        return f"**missed** by {value / target - 1:.0%} ({value:.3g} vs {target:.3g})"
    return f"**missed** by {1 - value / target:.0%} ({value:.3g} vs {target:.3g})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=5, help="Starts: x0 and validation ones.")
    parser.add_argument("--repeats", type=int, default=3, help="Alternating repeats per start.")
    parser.add_argument("--no-write", action="store_true", help="Print, do not write the doc.")
    args = parser.parse_args(argv)
    machine = machine_info()
    config = RunConfig(algorithm="always", rho_c=RHO_C)
    env = EventTriggeredMPCEnv(config, record_solve_time=False)
    scratch = EventTriggeredMPCEnv(config, record_solve_time=False)
    engine = R.engine_for(config)
    x0 = np.array(config.scenario.initial_state, dtype=float)
    starts = np.vstack([x0, start_states(config, "validation", args.starts - 1)])
    threshold = R.Threshold("tracking_error", BEST_THRESHOLD)

    always = steps_per_second(env, engine, R.Always(), AlwaysTrigger(), starts, args.repeats)
    best = steps_per_second(
        env,
        engine,
        threshold,
        ThresholdTrigger("tracking_error", BEST_THRESHOLD),
        starts,
        args.repeats,
    )
    never = steps_per_second(env, engine, R.Never(), NeverTrigger(), starts, args.repeats)
    one_pass = R.Lookahead(threshold)
    decisions = lookahead_decisions(env, engine, one_pass, starts)
    fresh = lookahead_decisions(env, engine, one_pass, starts[:2], reuse=False)
    nominal = lookahead_decisions(env, engine, R.Lookahead(threshold, model="nominal"), starts)
    python_ms, python_cost = python_lookahead_episode(env, scratch, engine, starts[0])
    c_ms = decisions.times_ms[: len(python_ms)]  # the x0 episode's decisions
    same_decisions = python_cost == decisions.costs[0]
    load_after = ", ".join(f"{x:.2f}" for x in os.getloadavg())

    def row(name: str, paired: Paired) -> str:
        return (
            f"| {name} | {statistics.mean(paired.solves_per_step):.2f} | {len(paired.python)} "
            f"| {statistics.median(paired.python):,.0f} | {statistics.median(paired.rollout):,.0f} "
            f"| {paired.ratio():.2f}x | {paired.largest_gap:.1e} |"
        )

    lines = [
        "# Rollout benchmark",
        "",
        "Generated by `bench/rollout_bench.py` (do not edit by hand; rerun it).",
        "",
        f"Machine: {machine}; load average at the end {load_after}.",
        "The machine was shared with other helpers' jobs while this ran (2 cores, load average",
        "above): Python and C episodes alternate, and the figures are medians over episodes.",
        "",
        f"Scenario: paper defaults (P = 50 m, horizon 5, dt = 0.2 s, 100 steps), rho_c = {RHO_C};",
        f"starts: x0 and {args.starts - 1} validation starts, {args.repeats} alternating repeats.",
        f"Rollout library: `{engine.library.name}`.",
        "",
        "## Env steps per second with solves",
        "",
        "| rule | solves per step | episodes | Python env (steps/s) | C rollout (steps/s) "
        "| speed-up | largest cost gap |",
        "|---|---|---|---|---|---|---|",
        row("always", always),
        row(f"e^2 > {BEST_THRESHOLD} (best rule at rho_c = {RHO_C})", best),
        row("never (the forced first solve only; episodes may leave the band early)", never),
        "",
        f"- C rollout over the Python env with a solve at every step: **{always.ratio():.2f}x** "
        f"(target >= {SPEEDUP_TARGET:.0f}x: {verdict(always.ratio(), SPEEDUP_TARGET, at_most=False)}); "
        f"at the best rule **{best.ratio():.2f}x** "
        f"({verdict(best.ratio(), SPEEDUP_TARGET, at_most=False)}).",
        "- Why the ratio stays small with solves: both run the same compiled SQP (one C call per "
        "solve), which is most of a solving step; the C rollout removes the env's Python "
        "bookkeeping (observation, info dict, the policy's act), which is a few tens of "
        "microseconds per step. Without solves (the `never` row) the step is the plant's "
        "compiled RK4 and the ratio shows what the Python bookkeeping costs.",
        "- Largest cost gap: per step, C rollout against the env's -reward on the same episode "
        "(0 = equal bit for bit).",
        "",
        "## Lookahead decisions (one pass, rollouts to the episode's end)",
        "",
        "| lookahead | decisions | median (ms) | mean (ms) | p95 (ms) | decisions/s (mean) "
        "| simulated steps per decision | IPOPT fallbacks | mean without the fallbacks (ms) |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| plant model, base e^2 > {BEST_THRESHOLD} ({decisions.episodes} episodes) "
        + decisions.describe(),
        f"| the same without the branch cache ({fresh.episodes} episodes) " + fresh.describe(),
        f"| nominal model, same base ({nominal.episodes} episodes) " + nominal.describe(),
        "",
        f"- One-pass decision over a full episode at rho_c = {RHO_C}: median "
        f"**{decisions.median_ms:.2f} ms** (target <= {DECISION_TARGET_MS:.0f} ms: "
        f"{verdict(decisions.median_ms, DECISION_TARGET_MS, at_most=True)}); mean "
        f"{statistics.mean(decisions.times_ms):.2f} ms "
        f"({verdict(statistics.mean(decisions.times_ms), DECISION_TARGET_MS, at_most=True)}). "
        "The mean carries the decisions whose skip branch drifts into states where both SQP "
        "attempts fail: their IPOPT fallback (Python, called back from C) takes up to hundreds "
        "of milliseconds, as it would in the env (IPOPT in use: "
        f"{engine._nmpc.ipopt_backend}); without their wall time the mean is "
        f"{decisions.mean_without_fallbacks_ms:.2f} ms "
        f"({verdict(decisions.mean_without_fallbacks_ms, DECISION_TARGET_MS, at_most=True)}).",
        "- The same lookahead by stepping Python envs (restoring snapshots) on the x0 episode, "
        f"{len(python_ms)} decisions: median {statistics.median(python_ms):.1f} ms, mean "
        f"{statistics.mean(python_ms):.1f} ms per decision; the C lookahead on that episode: "
        f"median {statistics.median(c_ms):.2f} ms, mean {statistics.mean(c_ms):.2f} ms "
        f"({statistics.median(python_ms) / statistics.median(c_ms):.0f}x faster by the "
        "medians; both means carry IPOPT fallbacks, and the Python one simulates both branches of every decision). "
        "Same episode cost "
        f"{'bit for bit' if same_decisions else '**not equal**'} ({python_cost:.12f}).",
        "- Branch cache: with rollouts to the episode's end, the branch chosen at step t is, "
        "from its second step on, one of the two branches of step t+1; the plant model meets "
        "that state exactly and simulates only the other branch (same decisions, tested). The "
        "nominal model never meets the plant's next state and simulates both.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        write_doc(OUTPUT, text, ROOT)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
