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

3. Old vs new code (``--baseline-root DIR``, e.g. ``git worktree add /tmp/old-code b82cfb6``):
   for each ``--compare`` algorithm the same training (the throughput setup, ``--compare-steps``
   env steps, ``lstdq=50000`` style overrides per algorithm) runs in the baseline checkout and
   in ``--new-root`` (default: this checkout) through ``bench/training_profile.py --root ...
   --no-split --json`` subprocesses, alternating old/new (``--repeats`` pairs, the order flipped
   every pair); the medians of steps/s and of CPU seconds give the ratios. The load average is
   recorded before every run.
4. Profile split (``--split``): where each learner's time goes (env/MPC, forward passes,
   gradient steps, replay, driver/hooks), from ``bench/training_profile.py`` with its timers, for
   the new code and (with ``--baseline-root``) the old.

Writes docs/bench/training.md (unless ``--no-write``). One torch thread per process (as workers).

    .venv/bin/python bench/training_bench.py --baseline-root /tmp/old-code \
        --compare-steps 3000 lstdq=50000 --repeats 3 --split-steps 3000 --full-fraction 0.2
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import subprocess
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
PROFILE_SCRIPT = Path(__file__).resolve().parent / "training_profile.py"
# Per-learner steps/s targets of the new code over the baseline. Issue 34 ("Learner updates at
# the hardware limit") sets none per learner (its DDQN goal is the 50k-step time below); issue
# 20's were sac 2.0x, ppo_lstm 1.5x, lstdq 3.0x over b82cfb6.
SPEEDUP_TARGETS: dict[str, float] = {}
COMPARE_DEFAULT = ("ddqn", "ddqn_per", "ddqn_lstm_per", "sac")
SPLIT_DEFAULT = ("ddqn", "sac")
# The compile trial: DDQN's update at the paper's sizes (12 observations, 128-128-128, batch 64).
TRIAL_SIZES: dict[str, Any] = {
    "observation": 12,
    "hidden": (128, 128, 128),
    "actions": 2,
    "batch": 64,
}
LEARNED = tuple(name for name, spec in ALGORITHMS.items() if spec.learned)
DDQN_TARGET_S = 90.0  # issue 18: a 50,000-step ddqn run <= 1.5 min (issue 6 asked 2.5)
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


def load_average() -> tuple[float, float, float]:
    return os.getloadavg()


def steps_for(algorithm: str, spec: list[str], default: int = 3000) -> int:
    """``spec``: a default count and ``algorithm=count`` overrides, e.g. ``3000 lstdq=50000``."""
    for item in spec:
        name, _, value = item.rpartition("=")
        if not name:
            default = int(value)
        elif name == algorithm:
            return int(value)
    return default


def profile_run(root: Path, algorithm: str, steps: int, split: bool) -> dict[str, Any]:
    """One training in a subprocess running ``root``'s worker package (training_profile.py)."""
    command = [sys.executable, str(PROFILE_SCRIPT), "--algorithm", algorithm]
    command += ["--steps", str(steps), "--root", str(root), "--json"]
    if not split:
        command.append("--no-split")
    load = load_average()
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
    row: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    row["load_before"] = load
    return row


def compare(algorithm: str, steps: int, baseline: Path, new: Path, repeats: int) -> dict[str, Any]:
    """``repeats`` old/new pairs, alternating which goes first; medians and their ratios."""
    runs: dict[str, list[dict[str, Any]]] = {"old": [], "new": []}
    for repeat in range(repeats):
        order = [("old", baseline), ("new", new)]
        for side, root in order if repeat % 2 == 0 else order[::-1]:
            row = profile_run(root, algorithm, steps, split=False)
            runs[side].append(row)
            print(
                f"  {algorithm} {side}: {row['steps_per_s']:.0f} steps/s, "
                f"{row['cpu_steps_per_s']:.0f} steps/CPU-s, load {row['load_before'][0]:.2f}",
                flush=True,
            )
    out: dict[str, Any] = {"algorithm": algorithm, "steps": steps, "repeats": repeats}
    for side, rows in runs.items():
        out[f"{side}_steps_per_s"] = statistics.median(r["steps_per_s"] for r in rows)
        out[f"{side}_cpu_steps_per_s"] = statistics.median(r["cpu_steps_per_s"] for r in rows)
        out[f"{side}_cpu_s"] = statistics.median(r["cpu_s"] for r in rows)
        out[f"{side}_wall_s"] = statistics.median(r["wall_s"] for r in rows)
        out[f"{side}_return"] = [r["final_return"] for r in rows]
    out["ratio"] = out["new_steps_per_s"] / out["old_steps_per_s"]
    out["cpu_ratio"] = out["new_cpu_steps_per_s"] / out["old_cpu_steps_per_s"]
    out["loads"] = [r["load_before"][0] for rows in runs.values() for r in rows]
    return out


def render_comparison(
    comparisons: list[dict[str, Any]], baseline: Path, new: Path, baseline_label: str
) -> list[str]:
    lines = [
        "## Old vs new code, side by side",
        "",
        f"Baseline: `{baseline_label}` (checked out at `{baseline}`); new: `{new}`. Both run the",
        "same `bench/training_profile.py --no-split` training (the throughput setup above) in",
        "subprocesses, alternating old/new and flipping the order every pair. steps/s is env steps",
        "over all episodes after the first per second of wall time; steps/CPU-s the same steps per",
        "second of the process's CPU time (less affected by other load on the machine). Ratios are",
        "new over old, of the medians; targets (on steps/s) where an issue sets them.",
        "",
        "| algorithm | steps | pairs | old steps/s | new steps/s | ratio | old steps/CPU-s | new steps/CPU-s | CPU ratio | target | met | load avg (1 min) during runs |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        target = SPEEDUP_TARGETS.get(c["algorithm"])
        met = "-" if target is None else ("yes" if c["ratio"] >= target else "no")
        target_text = "-" if target is None else f"{target:.1f}x"
        lines.append(
            f"| {c['algorithm']} | {c['steps']} | {c['repeats']} | {c['old_steps_per_s']:.0f} | "
            f"{c['new_steps_per_s']:.0f} | {c['ratio']:.2f}x | {c['old_cpu_steps_per_s']:.0f} | "
            f"{c['new_cpu_steps_per_s']:.0f} | {c['cpu_ratio']:.2f}x | {target_text} | {met} | "
            f"{min(c['loads']):.1f} to {max(c['loads']):.1f} |"
        )
    lines.append("")
    for c in comparisons:
        target = SPEEDUP_TARGETS.get(c["algorithm"])
        if target is not None and c["ratio"] < target:
            lines.append(
                f"- {c['algorithm']}: {c['ratio']:.2f}x, short of the {target:.1f}x target by "
                f"{target - c['ratio']:.2f} ({100 * (1 - c['ratio'] / target):.0f} %)."
            )
    returns = [
        f"{c['algorithm']} old {', '.join(f'{r:.4f}' for r in c['old_return'])} / new "
        f"{', '.join(f'{r:.4f}' for r in c['new_return'])}"
        for c in comparisons
    ]
    lines += [
        "",
        "Final evaluation returns of the runs (same seed, so equal when the computation is):",
        "",
    ]
    lines += [f"- {text}" for text in returns]
    lines.append("")
    return lines


def render_splits(splits: list[dict[str, Any]]) -> list[str]:
    lines = [
        "## Where the step time goes",
        "",
        "From `bench/training_profile.py` (its timers on; buckets exclusive; `driver and hooks` is",
        "the rest of `Agent.learn`: the episode driver or SB3's loop, callbacks, wrappers). Per env",
        "step of the profiled run, in ms (wall time, so inflated by the machine's load).",
        "",
    ]
    for split in splits:
        sides = [side for side in ("old", "new") if side in split]
        steps = split["steps"]
        header = "| bucket | " + " | ".join(f"{side} (ms/step) | {side} share" for side in sides)
        lines += [
            f"### {split['algorithm']}, {steps} steps",
            "",
            header + " |",
            "|---|" + "---|---|" * len(sides),
        ]
        buckets = list(split[sides[-1]]["buckets_s"])
        for name in buckets:
            cells = []
            for side in sides:
                values = split[side]["buckets_s"]
                total = sum(values.values())
                cells.append(
                    f"{1000 * values[name] / steps:.3f} | {100 * values[name] / total:.1f} %"
                )
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        cells = []
        for side in sides:
            values = split[side]["buckets_s"]
            cells.append(f"{1000 * sum(values.values()) / steps:.3f} | 100 %")
        lines.append("| **total (learn)** | " + " | ".join(cells) + " |")
        loads = ", ".join(f"{side} {split[side]['load_before'][0]:.2f}" for side in sides)
        lines += ["", f"Load average (1 min) before the runs: {loads}.", ""]
    return lines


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
            f"{ddqn_s / 60:.2f} min; target {DDQN_TARGET_S / 60:g} min; ratio to target "
            f"{ddqn_s / DDQN_TARGET_S:.2f}.",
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


def compile_trial_child() -> dict[str, Any]:
    """In its own process: DDQN's lean update (``ddqn.LeanQUpdate``'s computation on random
    data) eager and with its loss under ``torch.compile`` (inductor, CPU); CPU ms per update
    (medians of 7 blocks of 300, alternating) and the compile's wall and CPU time."""
    import tempfile

    import torch as th
    import torch.nn.functional as F

    from worker.agents.networks import FunctionalMLP, LeanFusedAdam, clip_grad_norm_, mlp

    th.set_num_threads(1)
    th.manual_seed(0)
    sizes = TRIAL_SIZES
    online_net = mlp(sizes["observation"], sizes["hidden"], sizes["actions"])
    target_net = mlp(sizes["observation"], sizes["hidden"], sizes["actions"])
    target_net.load_state_dict(online_net.state_dict())
    online, target = FunctionalMLP(online_net), FunctionalMLP(target_net)
    parameters = list(online_net.parameters())
    optimizer = LeanFusedAdam(parameters, 1e-3)
    b = sizes["batch"]
    batch = (
        th.randn(b, sizes["observation"]),
        th.randn(b, sizes["observation"]),
        th.randint(0, sizes["actions"], (b, 1)),
        th.randn(b, 1),
        th.zeros(b, 1),
    )

    def loss(obs: Any, next_obs: Any, actions: Any, rewards: Any, dones: Any) -> Any:
        with th.no_grad():
            next_actions = online(next_obs).argmax(dim=1, keepdim=True)
            targets = rewards + (1.0 - dones) * 0.99 * th.gather(target(next_obs), 1, next_actions)
        current = th.gather(online(obs), 1, actions)
        return F.smooth_l1_loss(current, targets)

    def step(loss_function: Any) -> None:
        gradients = th.autograd.grad(loss_function(*batch), parameters)
        clip_grad_norm_(gradients, 10.0)
        optimizer.step(gradients)

    with tempfile.TemporaryDirectory(prefix="empc-inductor-") as cache:
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = cache  # nothing left in the temp directory
        wall, cpu = time.perf_counter(), time.process_time()
        compiled = th.compile(loss, backend="inductor", dynamic=False)
        step(compiled)
        compile_wall, compile_cpu = time.perf_counter() - wall, time.process_time() - cpu
        blocks: dict[str, list[float]] = {"eager": [], "compiled": []}
        for _ in range(7):
            for name, function in (("eager", loss), ("compiled", compiled)):
                started = time.process_time()
                for _ in range(300):
                    step(function)
                blocks[name].append(1000 * (time.process_time() - started) / 300)
    return {
        "eager_ms": statistics.median(blocks["eager"]),
        "compiled_ms": statistics.median(blocks["compiled"]),
        "compile_wall_s": compile_wall,
        "compile_cpu_s": compile_cpu,
        "torch": th.__version__,
    }


def compile_trial() -> dict[str, Any]:
    command = [sys.executable, str(Path(__file__).resolve()), "--compile-trial-child"]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
    row: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return row


def render_compile_trial(trial: dict[str, Any]) -> list[str]:
    ratio = trial["eager_ms"] / trial["compiled_ms"]
    verdict = (
        "compiled wins"
        if ratio > 1.0
        else "eager wins: torch.compile is not used (every run records `learner_path`, eager)"
    )
    hidden = "-".join(str(h) for h in TRIAL_SIZES["hidden"])
    return [
        "## torch.compile on the update step",
        "",
        f"DDQN's lean update at the paper's sizes ({TRIAL_SIZES['observation']} observations, "
        f"{hidden}, batch {TRIAL_SIZES['batch']}) on random data, in its own process: the loss "
        "(both forwards, double-Q target, Huber) eager or under `torch.compile` (inductor, CPU, "
        "static shapes), gradients from `torch.autograd.grad`, the clip and the fused Adam kernel "
        "eager in both. CPU ms per update, medians of 7 alternating blocks of 300.",
        "",
        "| eager (ms/update) | compiled (ms/update) | eager / compiled | compile wall (s) | compile CPU of this process (s) |",
        "|---|---|---|---|---|",
        f"| {trial['eager_ms']:.3f} | {trial['compiled_ms']:.3f} | {ratio:.2f}x | "
        f"{trial['compile_wall_s']:.1f} | {trial['compile_cpu_s']:.1f} |",
        "",
        f"Verdict: {verdict}.",
        "",
    ]


def prepare_compiled_ipopt() -> str:
    """Build the paper problem's compiled IPOPT library first (once per machine), so that no
    measurement runs the uncompiled fallback while a background builder compiles it."""
    from worker.empc.env import EventTriggeredMPCEnv

    started = time.perf_counter()
    nmpc = EventTriggeredMPCEnv(RunConfig(algorithm="always", rho_c=0.01)).nmpc
    library = nmpc.compile_ipopt_now()
    took = time.perf_counter() - started
    if library is None:
        return "compiled IPOPT: unavailable (the IPOPT fallback runs uncompiled)"
    return f"compiled IPOPT: {library.name} ready before the measurements ({took:.1f} s)"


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
    parser.add_argument(
        "--baseline-root",
        type=Path,
        default=None,
        help="A checkout of the old code (git worktree) to compare against.",
    )
    parser.add_argument(
        "--baseline-label", default="baseline", help="What the baseline is (e.g. a commit)."
    )
    parser.add_argument(
        "--new-root", type=Path, default=ROOT, help="The new code's checkout (default: this one)."
    )
    parser.add_argument("--compare", nargs="*", default=list(COMPARE_DEFAULT))
    parser.add_argument(
        "--compare-steps", nargs="*", default=["3000"], help="e.g. 3000 lstdq=50000"
    )
    parser.add_argument(
        "--repeats", nargs="*", default=["3"], help="Old/new pairs per algorithm, e.g. 3 lstdq=1"
    )
    parser.add_argument("--split", nargs="*", default=list(SPLIT_DEFAULT))
    parser.add_argument("--split-steps", nargs="*", default=["3000"], help="e.g. 3000 lstdq=10000")
    parser.add_argument(
        "--compile-trial",
        action="store_true",
        help="Also time DDQN's update eager against torch.compile (a few minutes to compile).",
    )
    parser.add_argument("--compile-trial-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.compile_trial_child:
        print(json.dumps(compile_trial_child()))
        return 0
    import torch

    torch.set_num_threads(1)
    ipopt_note = prepare_compiled_ipopt()
    print(ipopt_note, flush=True)
    start_load = load_average()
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
    comparisons = []
    new_root = args.new_root.resolve()
    if args.baseline_root is not None:
        for algorithm in args.compare:
            steps = steps_for(algorithm, args.compare_steps)
            print(f"comparing {algorithm} ({steps} steps)", flush=True)
            comparisons.append(
                compare(
                    algorithm,
                    steps,
                    args.baseline_root.resolve(),
                    new_root,
                    steps_for(algorithm, args.repeats, 3),
                )
            )
            c = comparisons[-1]
            print(f"{algorithm}: ratio {c['ratio']:.2f}x (CPU {c['cpu_ratio']:.2f}x)", flush=True)
    splits = []
    for algorithm in args.split:
        steps = steps_for(algorithm, args.split_steps)
        split: dict[str, Any] = {"algorithm": algorithm, "steps": steps}
        roots = [("new", new_root)]
        if args.baseline_root is not None:
            roots.insert(0, ("old", args.baseline_root.resolve()))
        for side, root in roots:
            split[side] = profile_run(root, algorithm, steps, split=True)
            print(f"split {algorithm} {side}: {split[side]['buckets_s']}", flush=True)
        splits.append(split)
    trial = None
    if args.compile_trial:
        trial = compile_trial()
        print(f"compile trial: {trial}", flush=True)
    end_load = load_average()
    text = render(rows, full, info, args.note)
    extra = [
        "",
        f"Load average (1, 5, 15 min) at the start {', '.join(f'{v:.2f}' for v in start_load)}; "
        f"at the end {', '.join(f'{v:.2f}' for v in end_load)} (`os.getloadavg()`; on this "
        "machine's cores the benchmark's own process counts 1.0; more is other work).",
        "",
        f"{ipopt_note} (`worker/empc/compiled_ipopt.py`: IPOPT, the fallback when both SQP "
        "attempts fail, on compiled NLP functions; the old code has no such library).",
        "",
    ]
    if comparisons:
        extra += render_comparison(
            comparisons, args.baseline_root.resolve(), new_root, args.baseline_label
        )
    if splits:
        extra += render_splits(splits)
    if trial is not None:
        extra += render_compile_trial(trial)
    text = text.rstrip("\n") + "\n" + "\n".join(extra)
    if not args.no_write:
        OUTPUT.parent.mkdir(parents=True, exist_ok=True)
        OUTPUT.write_text(text)
        print(f"wrote {OUTPUT.relative_to(ROOT)}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
