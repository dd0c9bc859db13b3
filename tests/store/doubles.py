"""Test doubles for ``train`` (``EMPC_TEST_RUN_FUNCTION=tests.store.doubles:scripted``).

``scripted`` reads its behaviour from the validated RunConfig so that one worker can execute runs
that behave differently:

- ``seed % 100`` picks the behaviour (``BEHAVIOURS``);
- ``eval_episodes`` is the number of episodes it reports;
- ``scenario.episode_duration_s / 100`` is how long each episode sleeps (1.0 -> 10 ms), times
  ``EMPC_TEST_PAUSE_SCALE`` when set (0: no sleep, for real grids' configs run as doubles).

Its result carries an evaluation JSON and one evaluated (final model, x0 set) episode per
reported episode. A re-evaluation config (``config.reevaluation``) first reads each checkpoint
it names (the worker must have made the paths absolute) and logs "checkpoint <kind>: <path>
(<bytes> bytes)".

Each execution appends "run_id attempt pid" to the file named by ``EMPC_TEST_EXECUTION_LOG`` (the
run id and attempt come from ``output_dir``, ``.../run-<id>/attempt-<n>``), so tests can check that
every run executed exactly once.
"""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path

import numpy as np

from worker.config import RunConfig
from worker.config.sink import (
    EpisodeRecord,
    EvaluatedEpisodeRecord,
    EvaluationRecord,
    RunResult,
    TrainingSink,
)

OK = 0
RAISE = 1
NAN_EPISODE = 2
NAN_SUMMARY = 3
KILL_SELF = 4
HANG = 5  # ignores should_stop, sleeps "forever"
NAN_TRACE = 6
WRITE_ARTIFACT = 7
DUPLICATE_EPISODE = 8  # reports episode index 0 every time
NAN_EVALUATION = 9  # an evaluated episode of the result has a NaN cost
BEHAVIOURS = {
    OK: "ok",
    RAISE: "raise",
    NAN_EPISODE: "nan_episode",
    NAN_SUMMARY: "nan_summary",
    KILL_SELF: "kill_self",
    HANG: "hang",
    NAN_TRACE: "nan_trace",
    WRITE_ARTIFACT: "artifact",
    DUPLICATE_EPISODE: "duplicate_episode",
    NAN_EVALUATION: "nan_evaluation",
}
HANG_S = 3600.0
PAUSE_SCALE = float(os.environ.get("EMPC_TEST_PAUSE_SCALE") or 1.0)
TRACE_STEPS = 5


def seed_for(behaviour: int, identity: int = 0) -> int:
    return identity * 100 + behaviour


def _record_execution(output_dir: Path | None) -> None:
    target = os.environ.get("EMPC_TEST_EXECUTION_LOG")
    if not target or output_dir is None:
        return
    run_id = output_dir.parent.name.removeprefix("run-")
    attempt = output_dir.name.removeprefix("attempt-")
    with open(target, "a") as handle:  # one short O_APPEND write: atomic between processes
        handle.write(f"{run_id} {attempt} {os.getpid()}\n")


def _trace(episode: int, poison: bool) -> dict[str, np.ndarray]:
    t = np.arange(1, TRACE_STEPS + 1) * 0.2
    l_y = np.sin(t + episode)
    if poison:
        l_y[2] = math.nan
    return {"t": t, "l_y": l_y, "a": np.ones(TRACE_STEPS, dtype=np.int8)}


def scripted(config: RunConfig, sink: TrainingSink, *, output_dir: Path | None = None) -> RunResult:
    _record_execution(output_dir)
    sink.log(f"niceness {os.nice(0)}")  # the worker's EMPC_WORKER_RUN_NICE, seen from the run
    behaviour = config.seed % 100
    if config.reevaluation is not None:
        for kind, path in config.reevaluation.checkpoints.items():
            if not Path(path).is_absolute():
                raise RuntimeError(f"checkpoint {kind}: {path} was not resolved")
            sink.log(f"checkpoint {kind}: {path} ({len(Path(path).read_bytes())} bytes)")
    pause_s = config.scenario.episode_duration_s / 100 * PAUSE_SCALE
    if behaviour == RAISE:
        raise RuntimeError("scripted failure: the MPC solver diverged")
    env_step = completed = 0
    stopped = False
    for episode in range(config.eval_episodes):
        if sink.should_stop() and behaviour != HANG:
            stopped = True
            break
        time.sleep(pause_s)
        if behaviour == KILL_SELF and episode == 1:
            os.kill(os.getpid(), signal.SIGKILL)
        if behaviour == HANG and episode == 1:
            time.sleep(HANG_S)
        env_step += TRACE_STEPS
        train_return = math.nan if behaviour == NAN_EPISODE and episode == 1 else -1.0 - episode
        index = 0 if behaviour == DUPLICATE_EPISODE else episode
        sink.episode_finished(EpisodeRecord(index, env_step, train_return, 0.8, 0.05, TRACE_STEPS))
        sink.evaluation_finished(
            EvaluationRecord(
                episode,
                env_step,
                -1.0 - episode,
                1.0 + episode,
                0.8,
                0.05,
                4,
                0.01,
                trace=_trace(episode, behaviour == NAN_TRACE and episode == 1),
            )
        )
        sink.progress((episode + 1) / config.eval_episodes)
        sink.log(f"episode {episode} done")
        completed += 1
    artifacts = {}
    if behaviour == WRITE_ARTIFACT and output_dir is not None:
        checkpoint = output_dir / "final.bin"
        checkpoint.write_bytes(b"checkpoint-bytes")
        artifacts["final"] = str(checkpoint)
    summary = {
        "return": -1.0,
        "cost": 1.0,
        "A_f": 0.8,
        "E_mpc": 0.05,
        "mpc_solves": 4.0,
        "mpc_time_s": 0.01,
        "wall_time_s": 0.1,
    }
    if behaviour == NAN_SUMMARY:
        summary["E_mpc"] = math.inf
    evaluated = [
        EvaluatedEpisodeRecord(
            model="final",
            set="x0",
            index=index,
            return_=-1.0 - index,
            cost=math.nan if behaviour == NAN_EVALUATION else 1.0 + index,
            A_f=0.8,
            E_mpc=0.05,
            mpc_solves=4,
            mpc_time_s=0.01,
            length=TRACE_STEPS,
            outcome="ok",
        )
        for index in range(completed)
    ]
    evaluation = {
        "action_selection": config.action_selection,
        "summary_sets": ["x0"],
        "models": {"final": {"x0": {"n": float(len(evaluated)), "cost": 1.0}}},
    }
    return RunResult(
        summary=summary,
        artifacts=artifacts,
        stopped_early=stopped,
        evaluation=evaluation,
        evaluation_episodes=evaluated,
    )
