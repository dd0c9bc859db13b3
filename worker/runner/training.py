"""Train and evaluate one ``RunConfig``, reporting through a ``TrainingSink``.

Baselines (``always``, ``periodic``, ``threshold``, ``random``, ``lookahead``) have nothing to
train: their run is the final evaluation (``config.eval_episodes`` x0 episodes, ``eval_random_episodes`` randomised
ones, then the validation and test starts of ``config.evaluation``), each episode reported as an
episode and an evaluation; so have baseline plugins (``docs/plugins.md``). Learned algorithms,
built in or plugins, are delegated to ``worker.agents``; a re-evaluation (``config.reevaluation``)
evaluates stored checkpoints. Nothing here knows about databases.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

from worker.config import RunConfig
from worker.config.sink import (
    MODEL_FINAL,
    SET_RANDOM,
    SET_X0,
    EpisodeRecord,
    EvaluationRecord,
    RunResult,
    TrainingSink,
)

if TYPE_CHECKING:
    from worker.empc.evaluation import EpisodeEvaluation
    from worker.empc.triggers import TriggerPolicy

# Sets whose episodes keep their per-step trace (the validation and test starts keep metrics).
TRACED_SETS = frozenset({SET_X0, SET_RANDOM})


def train(config: RunConfig, sink: TrainingSink, *, output_dir: Path | None = None) -> RunResult:
    """Run ``config`` to completion (or until ``sink.should_stop()``) and return its summary."""
    if config.is_learned:
        from worker.runner.plugin_policies import register_plugin_agent

        register_plugin_agent(config.algorithm)
    if config.reevaluation is not None:
        from worker.agents.learning import reevaluate

        return reevaluate(config, sink)
    if config.is_learned:
        from worker.agents.learning import train_learned

        return train_learned(config, sink, output_dir=output_dir)
    return evaluate_baseline(config, sink)


def evaluate_baseline(config: RunConfig, sink: TrainingSink) -> RunResult:
    """Evaluate a baseline on every set of its final evaluation (x0, randomised, validation, test).

    Each episode is reported as an episode and as an evaluation (index = position in that
    order; traces for the x0 and randomised episodes only, to keep the store small); the
    summary is taken over the scored sets, as for learned runs, and ``validation_cost`` is what
    a calibration picks the baseline's setting by.
    """
    from worker.empc.env import EventTriggeredMPCEnv
    from worker.empc.evaluation import FinalEvaluation, evaluated_sets, iterate_set, set_size

    started = time.perf_counter()
    policy = baseline_policy(config)
    env = EventTriggeredMPCEnv(config)
    sets = evaluated_sets(config)
    total = sum(set_size(config, name) for name in sets)
    by_set: dict[str, list[EpisodeEvaluation]] = {}
    episode = env_step = 0
    stopped = False
    for name in sets:
        for one in iterate_set(policy, config, name, env):
            by_set.setdefault(name, []).append(one)
            env_step += one.length
            _report_baseline_episode(sink, one, episode, env_step, with_trace=name in TRACED_SETS)
            episode += 1
            sink.progress(episode / total)
            if sink.should_stop():
                stopped = episode < total
                break
        if stopped:
            break
    evaluation = FinalEvaluation(
        config,
        {MODEL_FINAL: by_set},
        mpc_backend=env.nmpc.backend,
        mpc_backend_note=env.nmpc.backend_note,
        ipopt_backend=env.nmpc.ipopt_backend,
    )
    summary = evaluation.summary()
    summary["wall_time_s"] = time.perf_counter() - started
    description = evaluation.description()
    decision_stats = getattr(policy, "decision_stats", None)
    if callable(decision_stats):  # a lookahead: simulated steps and wall time per decision
        stats = decision_stats()
        summary.update(stats)
        description["decisions"] = stats
    return RunResult(
        summary=summary,
        stopped_early=stopped,
        evaluation=description,
        evaluation_episodes=evaluation.records(),
    )


def baseline_policy(config: RunConfig) -> TriggerPolicy:
    """The trigger policy of a baseline ``config``: built in or a plugin's."""
    from worker.runner.plugin_policies import build_plugin_baseline, plugin_spec

    if plugin_spec(config.algorithm) is not None:
        policy: TriggerPolicy = build_plugin_baseline(config)
        return policy
    from worker.empc.triggers import make_baseline_policy

    return make_baseline_policy(config)


def _report_baseline_episode(
    sink: TrainingSink, one: EpisodeEvaluation, episode: int, env_step: int, *, with_trace: bool
) -> None:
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
        EvaluationRecord.of(
            one, episode=episode, env_step=env_step, trace=one.trace if with_trace else None
        )
    )
