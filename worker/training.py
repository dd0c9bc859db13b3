"""Train and evaluate one ``RunConfig``, reporting through a ``TrainingSink``.

Baselines (``always``, ``periodic``, ``threshold``, ``random``) have nothing to train: their run is
``config.eval_episodes`` deterministic evaluation episodes plus ``eval_random_episodes`` from
randomised initial states, each reported as an episode and an evaluation. Learned algorithms are
delegated to ``worker.agents``. Nothing here knows about databases.
"""

from __future__ import annotations

import time
from pathlib import Path

from worker.config import RANDOM_EVALUATION_SEED_OFFSET, RunConfig
from worker.sink import (
    EpisodeRecord,
    EvaluationRecord,
    RunResult,
    TrainingSink,
    summarize_episodes,
)


def train(config: RunConfig, sink: TrainingSink, *, output_dir: Path | None = None) -> RunResult:
    """Run ``config`` to completion (or until ``sink.should_stop()``) and return its summary."""
    if config.is_learned:
        from worker.agents.learning import train_learned

        return train_learned(config, sink, output_dir=output_dir)
    return evaluate_baseline(config, sink)


def evaluate_baseline(config: RunConfig, sink: TrainingSink) -> RunResult:
    """Evaluate a baseline: deterministic episodes, then randomised-start ones.

    Each episode is reported as an episode and as an evaluation (index = position in that
    order); the summary is the mean over all of them, as for learned runs.
    """
    from worker.empc.evaluation import evaluate
    from worker.empc.triggers import make_baseline_policy

    started = time.perf_counter()
    policy = make_baseline_policy(config)
    plan = [(config.seed + i, False) for i in range(config.eval_episodes)] + [
        (config.seed + RANDOM_EVALUATION_SEED_OFFSET + i, True)
        for i in range(config.eval_random_episodes)
    ]
    finals = []
    env_step = 0
    stopped = False
    for episode, (seed, randomized) in enumerate(plan):
        if sink.should_stop():
            stopped = True
            break
        result = evaluate(policy, config, episodes=1, seed=seed, randomize_initial_state=randomized)
        one = result.episodes[0]
        env_step += one.length
        sink.episode_finished(
            EpisodeRecord(
                episode=episode,
                env_step=env_step,
                train_return=one.return_,
                A_f=one.A_f,
                E_mpc=one.E_mpc,
                length=one.length,
            )
        )
        sink.evaluation_finished(
            EvaluationRecord(
                episode=episode,
                env_step=env_step,
                eval_return=one.return_,
                cost=one.cost,
                A_f=one.A_f,
                E_mpc=one.E_mpc,
                mpc_solves=one.mpc_solves,
                mpc_time_s=one.mpc_time_s,
                trace=one.trace,
            )
        )
        finals.append(one)
        sink.progress((episode + 1) / len(plan))
    summary = summarize_episodes(finals)
    summary["wall_time_s"] = time.perf_counter() - started
    return RunResult(summary=summary, stopped_early=stopped)
