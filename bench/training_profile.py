"""Where a learner's training time goes: env/MPC against learner work, for one code checkout.

    .venv/bin/python bench/training_profile.py --algorithm sac --steps 3000
    .venv/bin/python bench/training_profile.py --algorithm lstdq --steps 50000 --root /tmp/old-code --json

Trains ``--algorithm`` with its default (paper) hyperparameters on the paper scenario (rho_c =
0.01, P = 50 m, 100-step episodes, no periodic evaluation; the training benchmark's setup)
through ``worker.runner.training.train``, with thin timers around the functions that make up a step:

- ``env: MPC solve`` (``NMPC.solve`` but its IPOPT fallback), ``env: IPOPT fallback``
  (``NMPC._solve_ipopt``: IPOPT after both SQP attempts failed) and ``env: rest`` (the rest of
  ``EventTriggeredMPCEnv.step`` and ``reset``: plant, prediction, reward, info dict);
- learner buckets per algorithm (acting forward passes, gradient steps, replay/rollout storage,
  batch sampling and tensor conversion, LSTD-Q solves);
- ``driver and hooks``: everything else inside ``Agent.learn`` (the episode driver or SB3's loop,
  callbacks, step reports, info handling, wrappers).

A timer costs about a microsecond per call (a handful of calls per env step). Buckets are
exclusive: time in a nested timed function is charged to the inner bucket only, and only calls
made inside ``Agent.learn`` count (not model construction or the final evaluation). ``--root`` runs
another checkout's ``worker`` package (e.g. a ``git worktree`` of an older commit) with this
script, so old and new code are profiled the same way; functions a checkout lacks are skipped.
``--no-split`` runs without timers (for throughput comparisons). Prints a table, or one JSON
object with ``--json`` (``bench/training_bench.py`` calls this script in subprocesses); the JSON
also has the process CPU time of ``train`` (``cpu_s``), steadier than wall time on a loaded
machine.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

# Every bucket a learner may report, in display order (absent ones are reported as 0).
ENV_BUCKETS = ("env: MPC solve", "env: IPOPT fallback", "env: rest")
LEARNER_BUCKETS = (
    "act: forward pass",
    "learn: gradient steps",
    "learn: batch sampling + tensor conversion",
    "learn: LSTD-Q solve",
    "store: replay / rollout buffer",
)
DRIVER_BUCKET = "driver and hooks"
LEARNERS = {  # the Agent class whose learn() is the profiled window
    "sac": ("worker.agents.discrete_sac", "DiscreteSAC"),
    "lstdq": ("worker.agents.lstdq", "LSTDQ"),
    "ppo": ("worker.agents.sb3_ppo", "PPOAgent"),
    "ppo_lstm": ("worker.agents.sb3_recurrent_ppo", "RecurrentPPOAgent"),
    "ddqn": ("worker.agents.sb3_ddqn", "DDQNAgent"),
}
# Where the SB3 adapters lived before worker/agents/sb3_agents.py was split (older checkouts).
OLD_HOMES = {
    "worker.agents.sb3_ppo": "worker.agents.sb3_agents",
    "worker.agents.sb3_recurrent_ppo": "worker.agents.sb3_agents",
    "worker.agents.sb3_ddqn": "worker.agents.sb3_agents",
    "worker.agents.lean_recurrent_ppo": "worker.agents.sb3_agents",
}


def _import_home(module_name: str) -> Any:
    """``module_name``, or in a checkout from before the split its old home."""
    import importlib

    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError:
        return importlib.import_module(OLD_HOMES[module_name])


def _targets(algorithm: str) -> list[tuple[str, str, str, str]]:
    """(module, class, method, bucket) of the timed functions of ``algorithm``."""
    env = [
        ("worker.empc.nmpc", "NMPC", "solve", "env: MPC solve"),
        # Inside a solve: the IPOPT fallback after both SQP attempts failed (exclusive buckets).
        ("worker.empc.nmpc", "NMPC", "_solve_ipopt", "env: IPOPT fallback"),
        ("worker.empc.env", "EventTriggeredMPCEnv", "step", "env: rest"),
        ("worker.empc.env", "EventTriggeredMPCEnv", "reset", "env: rest"),
    ]
    if algorithm == "sac":
        return [
            *env,
            ("worker.agents.discrete_sac", "DiscreteSAC", "_sample_action", "act: forward pass"),
            ("worker.agents.discrete_sac", "DiscreteSAC", "update", "learn: gradient steps"),
            # Since 8f03baa training calls _update directly (update() is the one with statistics).
            ("worker.agents.discrete_sac", "DiscreteSAC", "_update", "learn: gradient steps"),
            (
                "worker.agents.discrete_sac",
                "DiscreteSAC",
                "_sample_batch",
                "learn: batch sampling + tensor conversion",
            ),
            (
                "worker.agents.discrete_sac",
                "DiscreteSAC",
                "_record",
                "store: replay / rollout buffer",
            ),
        ]
    if algorithm == "lstdq":
        return [
            *env,
            ("worker.agents.lstdq", "LSTDQ", "_choose", "act: forward pass"),
            ("worker.agents.lstdq", "LSTDQ", "solve", "learn: LSTD-Q solve"),
            ("worker.agents.lstdq", "LSTDQ", "_record", "store: replay / rollout buffer"),
        ]
    if algorithm == "ddqn":
        return [
            *env,
            ("stable_baselines3.dqn.dqn", "DQN", "predict", "act: forward pass"),
            ("worker.agents.ddqn", "DoubleDQN", "train", "learn: gradient steps"),
            (
                "stable_baselines3.common.buffers",
                "ReplayBuffer",
                "sample",
                "learn: batch sampling + tensor conversion",
            ),
            (
                "stable_baselines3.common.buffers",
                "ReplayBuffer",
                "add",
                "store: replay / rollout buffer",
            ),
        ]
    if algorithm in ("ppo", "ppo_lstm"):
        module = (
            "sb3_contrib.ppo_recurrent.ppo_recurrent"
            if algorithm == "ppo_lstm"
            else ("stable_baselines3.ppo.ppo")
        )
        cls = "RecurrentPPO" if algorithm == "ppo_lstm" else "PPO"
        policies = (
            ("sb3_contrib.common.recurrent.policies", "RecurrentActorCriticPolicy")
            if algorithm == "ppo_lstm"
            else ("stable_baselines3.common.policies", "ActorCriticPolicy")
        )
        buffers = (
            ("sb3_contrib.common.recurrent.buffers", "RecurrentRolloutBuffer")
            if algorithm == "ppo_lstm"
            else ("stable_baselines3.common.buffers", "RolloutBuffer")
        )
        lean = (
            [  # the lean rollout path (absent in older checkouts)
                (
                    "worker.agents.lean_recurrent_ppo",
                    "LeanRolloutForward",
                    "step",
                    "act: forward pass",
                ),
                (
                    "worker.agents.lean_recurrent_ppo",
                    "LeanRolloutForward",
                    "values",
                    "act: forward pass",
                ),
                (
                    "worker.agents.lean_recurrent_ppo",
                    "",
                    "_add_to_rollout_buffer",
                    "store: replay / rollout buffer",
                ),
            ]
            if algorithm == "ppo_lstm"
            else []
        )
        return (
            env
            + lean
            + [
                # Rollout-time forward passes (train() runs its own under "gradient steps").
                (*policies, "forward", "act: forward pass"),
                (*policies, "predict_values", "act: forward pass"),
                (module, cls, "train", "learn: gradient steps"),
                (*buffers, "get", "learn: batch sampling + tensor conversion"),
                (*buffers, "_get_samples", "learn: batch sampling + tensor conversion"),
                (*buffers, "add", "store: replay / rollout buffer"),
                (*buffers, "compute_returns_and_advantage", "store: replay / rollout buffer"),
            ]
        )
    raise SystemExit(f"no profile buckets for {algorithm!r}")


class Timers:
    """Exclusive wall time per bucket: a nested timed call pauses its caller's bucket."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._stack: list[list[Any]] = []  # [bucket, started, child seconds]
        # Only calls inside Agent.learn count (not model construction or the final evaluation).
        self.active = False

    def wrap(self, function: Callable[..., Any], bucket: str) -> Callable[..., Any]:
        timers = self

        if getattr(function, "__wrapped_by_profile__", False):
            return function

        @functools.wraps(function)
        def timed(*args: Any, **kwargs: Any) -> Any:
            if not timers.active:
                return function(*args, **kwargs)
            frame: list[Any] = [bucket, time.perf_counter(), 0.0]
            timers._stack.append(frame)
            try:
                return function(*args, **kwargs)
            finally:
                timers._stack.pop()
                elapsed = time.perf_counter() - frame[1]
                timers.seconds[bucket] += elapsed - frame[2]
                timers.calls[bucket] += 1
                if timers._stack:
                    timers._stack[-1][2] += elapsed

        timed.__wrapped_by_profile__ = True  # type: ignore[attr-defined]
        return timed

    def install(self, targets: list[tuple[str, str, str, str]]) -> list[str]:
        import importlib

        skipped = []
        for module_name, class_name, method, bucket in targets:
            module = (
                _import_home(module_name)
                if module_name in OLD_HOMES
                else importlib.import_module(module_name)
            )
            if not class_name:  # a module-level function
                function = getattr(module, method, None)
                if function is None:
                    skipped.append(f"{module_name}.{method}")
                else:
                    setattr(module, method, self.wrap(function, bucket))
                continue
            cls = getattr(module, class_name, None)
            original = None if cls is None else cls.__dict__.get(method)
            if original is None:
                # Inherited (or absent): wrap what the class resolves to, on the class itself.
                original = getattr(cls, method, None) if cls is not None else None
                if original is None:
                    skipped.append(f"{class_name}.{method}")
                    continue
            setattr(cls, method, self.wrap(original, bucket))
        return skipped


def run(algorithm: str, steps: int, split: bool) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    from worker.config import RunConfig
    from worker.config.sink import EpisodeRecord, MemorySink
    from worker.runner.training import train

    timers = Timers()
    skipped = timers.install(_targets(algorithm)) if split else []
    learn_seconds = [0.0]
    if split:
        module_name, class_name = LEARNERS[algorithm]
        agent_class = getattr(_import_home(module_name), class_name)
        original_learn = agent_class.learn

        def learn(self: Any, *args: Any, **kw: Any) -> Any:
            started = time.perf_counter()
            timers.active = True
            try:
                return original_learn(self, *args, **kw)
            finally:
                timers.active = False
                learn_seconds[0] += time.perf_counter() - started

        agent_class.learn = learn

    class Sink(MemorySink):
        def __init__(self) -> None:
            super().__init__()
            self.ends: list[float] = [time.perf_counter()]
            self.cpu_ends: list[float] = [time.process_time()]

        def episode_finished(self, record: EpisodeRecord) -> None:
            super().episode_finished(record)
            self.ends.append(time.perf_counter())
            self.cpu_ends.append(time.process_time())

    config = RunConfig(
        algorithm=algorithm, total_steps=steps, rho_c=0.01, eval_every_episodes=100_000
    )
    sink = Sink()
    started, cpu_started = time.perf_counter(), time.process_time()
    result = train(config, sink)
    wall = time.perf_counter() - started
    cpu = time.process_time() - cpu_started
    steps_after_first = sum(e.length for e in sink.episodes[1:])
    window = sink.ends[-1] - sink.ends[1]
    cpu_window = sink.cpu_ends[-1] - sink.cpu_ends[1]
    out: dict[str, Any] = {
        "algorithm": algorithm,
        "steps": steps,
        "wall_s": wall,
        # CPU time of this process over the whole train() (less sensitive to a loaded machine).
        "cpu_s": cpu,
        "learn_s": learn_seconds[0],
        "window_s": window,
        "steps_per_s": steps_after_first / window,
        # The same rate per second of this process's CPU time (steadier on a loaded machine).
        "cpu_steps_per_s": steps_after_first / cpu_window,
        "final_return": result.summary["return"],
        "final_A_f": result.summary["A_f"],
        "train_returns": [e.train_return for e in sink.episodes],
        "skipped": skipped,
    }
    if split:
        buckets = {name: timers.seconds.get(name, 0.0) for name in ENV_BUCKETS + LEARNER_BUCKETS}
        timed = sum(buckets.values())
        buckets[DRIVER_BUCKET] = max(0.0, learn_seconds[0] - timed)
        out["buckets_s"] = buckets
        out["calls"] = dict(timers.calls)
    return out


def render_split(row: dict[str, Any]) -> list[str]:
    buckets = row["buckets_s"]
    total = sum(buckets.values())
    lines = [
        "| bucket | seconds | share |",
        "|---|---|---|",
    ]
    for name, seconds in buckets.items():
        lines.append(f"| {name} | {seconds:.2f} | {100 * seconds / total:.1f} % |")
    env = sum(buckets[name] for name in ENV_BUCKETS)
    lines.append(f"| **env total** | {env:.2f} | {100 * env / total:.1f} % |")
    lines.append(f"| **learner total** | {total - env:.2f} | {100 * (total - env) / total:.1f} % |")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithm", required=True)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1])
    parser.add_argument("--no-split", action="store_true", help="No timers: throughput only.")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    sys.path.insert(0, str(args.root.resolve()))
    row = run(args.algorithm, args.steps, split=not args.no_split)
    row["root"] = str(args.root)
    if args.json:
        print(json.dumps(row))
    else:
        print(f"{args.algorithm}: {row['steps_per_s']:.0f} steps/s, learn() {row['learn_s']:.1f} s")
        if "buckets_s" in row:
            print("\n".join(render_split(row)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
