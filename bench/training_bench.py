"""Training throughput of every learned algorithm, and the wall time of paper-budget runs.

    .venv/bin/python bench/training_bench.py                      # throughput + full runs
    .venv/bin/python bench/training_bench.py --full-fraction 0.2  # full runs measured on 20 %

1. Throughput: each learned algorithm trains with its default (paper) hyperparameters on the
   paper scenario (rho_c = 0.01, P = 50 m, 100 steps per episode) for ``--steps`` env steps with no
   periodic evaluation; the wall time of every training episode gives env steps/s (median, p95 of
   the per-episode time, i.e. the slow tail) - MPC solves included, as in a real run.
2. Full runs: ``ddqn_per`` for 50,000 steps and ``ppo_lstm`` for 1000 episodes (100,000 steps)
   through ``worker.training.train`` with the default evaluation every 10 episodes. With
   ``--full-fraction f < 1`` only that fraction of the budget is run and the wall time is
   extrapolated linearly (said so in the output).

Writes docs/bench/training.md (unless ``--no-write``). One torch thread per process (as workers).
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from machine import machine_info

from worker.config import RunConfig
from worker.hyperparams import ALGORITHMS
from worker.sink import EpisodeRecord, EvaluationRecord, MemorySink
from worker.training import train

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "docs" / "bench" / "training.md"
LEARNED = tuple(name for name, spec in ALGORITHMS.items() if spec.learned)
DDQN_TARGET_S = 150.0  # issue 6: a 50,000-step ddqn run <= 2.5 min
PPO_LSTM_TARGET_S = 720.0  # issue 6: ppo_lstm for 1000 episodes <= 12 min
FULL_RUNS: tuple[tuple[str, int, float | None], ...] = (
    ("ddqn_per", 50_000, None),
    ("ppo_lstm", 100_000, PPO_LSTM_TARGET_S),
)


class TimingSink(MemorySink):
    """Remembers when every episode ended."""

    def __init__(self) -> None:
        super().__init__()
        self.episode_end_times: list[float] = [time.perf_counter()]
        self.evaluation_seconds = 0.0

    def episode_finished(self, record: EpisodeRecord) -> None:
        super().episode_finished(record)
        self.episode_end_times.append(time.perf_counter())

    def evaluation_finished(self, record: EvaluationRecord) -> None:
        super().evaluation_finished(record)


def percentile(values: list[float], fraction: float) -> float:
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, round(fraction * (len(ordered) - 1))))
    return ordered[index]


def throughput(algorithm: str, steps: int) -> dict[str, Any]:
    config = RunConfig(
        algorithm=algorithm, total_steps=steps, rho_c=0.01, eval_every_episodes=100_000
    )
    sink = TimingSink()
    started = time.perf_counter()
    result = train(config, sink)
    wall = time.perf_counter() - started
    times = sink.episode_end_times
    # Skip the first episode: it includes model construction and (off-policy) the warm-up steps.
    durations = [b - a for a, b in itertools.pairwise(times[1:])]
    steps_after_first = sum(e.length for e in sink.episodes[1:])
    return {
        "algorithm": algorithm,
        "steps": steps,
        "wall_s": wall,
        # Overall rate: on-policy learners train between rollouts, so single episodes mislead.
        "steps_per_s": steps_after_first / (times[-1] - times[1]),
        "p95_episode_s": percentile(durations, 0.95),
        "median_episode_s": statistics.median(durations),
        "final_A_f": result.summary["A_f"],
    }


def full_run(algorithm: str, budget: int, fraction: float) -> dict[str, Any]:
    steps = max(100, round(budget * fraction / 100) * 100)
    config = RunConfig(algorithm=algorithm, total_steps=steps, rho_c=0.01)
    sink = TimingSink()
    started = time.perf_counter()
    result = train(config, sink)
    wall = time.perf_counter() - started
    # On-policy learners collect whole rollouts, so they may take more steps than asked.
    taken = max(steps, sink.episodes[-1].env_step if sink.episodes else steps)
    return {
        "algorithm": algorithm,
        "budget": budget,
        "measured_steps": taken,
        "measured_s": wall,
        "full_s": wall * budget / taken,
        "extrapolated": taken < budget,
        "summary": result.summary,
        "evaluations": len(sink.evaluations),
    }


def render(rows: list[dict[str, Any]], full: list[dict[str, Any]], info: str, note: str) -> str:
    lines = [
        "# Training benchmark",
        "",
        "Written by `bench/training_bench.py` (rerun it to refresh; numbers are never typed by hand).",
        "",
        f"Machine: {info}",
        "",
        note,
        "",
        "## Throughput with the paper's settings",
        "",
        "Default hyperparameters (paper Section V-A), rho_c = 0.01, P = 50 m, 100-step episodes, one torch",
        "thread, MPC solves included. The first episode (model construction, warm-up) is left out; steps/s is the",
        "rate over all episodes after the first (training between PPO rollouts included); the episode times",
        "show the spread (p95 = 95th percentile; for PPO the slow tail is the episodes that end a rollout).",
        "",
        "| algorithm | steps | wall (s) | env steps/s | median episode (s) | p95 episode (s) | 50k-step run (min, extrapolated) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['algorithm']} | {row['steps']} | {row['wall_s']:.1f} | {row['steps_per_s']:.0f} | "
            f"{row['median_episode_s']:.3f} | {row['p95_episode_s']:.3f} | "
            f"{50_000 / row['steps_per_s'] / 60:.2f} |"
        )
    ddqn = next((r for r in rows if r["algorithm"] == "ddqn"), None)
    if ddqn is not None:
        ddqn_s = 50_000 / ddqn["steps_per_s"]
        lines += [
            "",
            f"ddqn, 50,000 steps (from its throughput, without periodic evaluations): "
            f"{ddqn_s / 60:.2f} min; target 2.5 min; ratio to target {ddqn_s / DDQN_TARGET_S:.2f}.",
        ]
    lines += ["", "## Full paper-budget runs", ""]
    lines += [
        "Through `worker.training.train` with the default evaluation every 10 episodes and the final",
        "evaluation included.",
        "",
        "| algorithm | budget (steps) | measured steps | measured wall (s) | full-budget wall (min) | target (min) | ratio | final return | final A_f |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for run in full:
        target = PPO_LSTM_TARGET_S if run["algorithm"] == "ppo_lstm" else None
        ratio = f"{run['full_s'] / target:.2f}" if target else "-"
        target_text = f"{target / 60:.1f}" if target else "-"
        extrapolated = " (extrapolated linearly)" if run["extrapolated"] else ""
        lines.append(
            f"| {run['algorithm']} | {run['budget']} | {run['measured_steps']} | {run['measured_s']:.1f} | "
            f"{run['full_s'] / 60:.2f}{extrapolated} | {target_text} | {ratio} | "
            f"{run['summary']['return']:.4f} | {run['summary']['A_f']:.3f} |"
        )
    lines.append("")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps", type=int, default=3000, help="Env steps per throughput measurement."
    )
    parser.add_argument("--algorithms", nargs="*", default=list(LEARNED), choices=LEARNED)
    parser.add_argument(
        "--full-fraction",
        type=float,
        default=1.0,
        help="Fraction of the paper budget to run for the full-run figures (0 skips them).",
    )
    parser.add_argument(
        "--note", default="", help="Free text for the report (e.g. machine contention)."
    )
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    info = machine_info()
    print(info, flush=True)
    rows = []
    for algorithm in args.algorithms:
        row = throughput(algorithm, args.steps)
        rows.append(row)
        print(
            f"{algorithm}: {row['steps_per_s']:.0f} steps/s (p95 episode {row['p95_episode_s']:.3f} s)",
            flush=True,
        )
    full = []
    if args.full_fraction > 0:
        for algorithm, budget, _ in FULL_RUNS:
            run = full_run(algorithm, budget, min(1.0, args.full_fraction))
            full.append(run)
            print(
                f"{algorithm}: {run['measured_steps']} steps in {run['measured_s']:.1f} s -> "
                f"{run['full_s'] / 60:.2f} min for {run['budget']}",
                flush=True,
            )
    text = render(rows, full, info, args.note)
    if not args.no_write:
        OUTPUT.parent.mkdir(parents=True, exist_ok=True)
        OUTPUT.write_text(text)
        print(f"wrote {OUTPUT.relative_to(ROOT)}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
