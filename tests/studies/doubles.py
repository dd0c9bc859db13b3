"""A test double of ``train`` for studies (``EMPC_TEST_RUN_FUNCTION=tests.studies.doubles:quadratic``).

Deterministic and fast: ``config.total_steps // 100`` training episodes of 100 steps, sleeping
``scenario.episode_duration_s / 400`` s each, a periodic evaluation after every
``eval_every_episodes`` of them (not after the last, as the real learners do) and a final
evaluation. Every cost is ``100 * learning_rate + 1 / (episode + 1)``: a larger learning rate is
worse at every step, so the median pruner's verdicts follow the sampled learning rates. It stops
early when ``sink.should_stop()`` turns true (a prune), and reports what it did.
"""

from __future__ import annotations

import time
from pathlib import Path

from worker.config import RunConfig
from worker.config.sink import (
    EpisodeRecord,
    EvaluatedEpisodeRecord,
    EvaluationRecord,
    RunResult,
    TrainingSink,
)

EPISODE_STEPS = 100


def cost_at(learning_rate: float, episode: int) -> float:
    return 100.0 * learning_rate + 1.0 / (episode + 1)


def quadratic(
    config: RunConfig, sink: TrainingSink, *, output_dir: Path | None = None
) -> RunResult:
    learning_rate = float(config.hyperparameters["learning_rate"])
    episodes = max(1, config.total_steps // EPISODE_STEPS)
    pause_s = config.scenario.episode_duration_s / 400
    validation = config.evaluation.validation_starts > 0
    done = 0
    stopped = False
    for episode in range(episodes):
        time.sleep(pause_s)
        env_step = (episode + 1) * EPISODE_STEPS
        sink.episode_finished(EpisodeRecord(episode, env_step, -1.0, 0.5, 0.1, EPISODE_STEPS))
        done = episode + 1
        sink.progress(done / episodes)
        last = done == episodes
        if done % config.eval_every_episodes == 0 and not last:
            cost = cost_at(learning_rate, episode)
            sink.evaluation_finished(
                EvaluationRecord(
                    episode,
                    env_step,
                    -cost,
                    cost,
                    0.5,
                    0.1,
                    50,
                    0.01,
                    validation_cost=cost if validation else None,
                )
            )
        if sink.should_stop():
            stopped = not last
            sink.log(f"stop requested: ending training after episode {done}")
            break
    final = cost_at(learning_rate, done - 1)
    summary = {**summary_of(final), "mpc_solves": 50.0, "wall_time_s": 0.1}
    if validation:
        summary["validation_cost"] = final
    sink.evaluation_finished(
        EvaluationRecord(
            max(0, done - 1),
            done * EPISODE_STEPS,
            -final,
            final,
            0.5,
            0.1,
            50,
            0.01,
            validation_cost=final if validation else None,
        )
    )
    episode_record = EvaluatedEpisodeRecord(
        "final", "x0", 0, -final, final, 0.5, 0.1, 50, 0.01, EPISODE_STEPS, "ok"
    )
    return RunResult(
        summary=summary,
        stopped_early=stopped,
        evaluation={"action_selection": config.action_selection, "summary_sets": ["x0"]},
        evaluation_episodes=[episode_record],
    )


def summary_of(cost: float) -> dict[str, float]:
    """A complete run summary of cost ``cost`` (the other keys fixed): what a run stores."""
    return {
        "return": -cost,
        "cost": cost,
        "A_f": 0.5,
        "E_mpc": 0.1,
        "mpc_solves": 10.0,
        "mpc_time_s": 0.01,
        "wall_time_s": 1.0,
        "cost_std": 0.0,
        "A_f_std": 0.0,
        "E_mpc_std": 0.0,
        "outcome_ok": 1.0,
        "outcome_off_path": 0.0,
        "outcome_left_band": 0.0,
        "guard_solves": 0.0,
    }
