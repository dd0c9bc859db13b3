"""Training driver of the learned trigger policies: ``train_learned(config, sink)``.

Builds the eMPC env and the agent from the ``RunConfig``, trains for ``config.total_steps`` env
steps, reports each training episode, evaluates the greedy policy every
``config.eval_every_episodes`` episodes on a separate env (one deterministic episode from the
fixed initial state, with the same ``evaluate`` as the baselines), keeps the best-by-evaluation
checkpoint, and ends with a final evaluation (``eval_episodes`` deterministic episodes plus
``eval_random_episodes`` randomised-start ones) whose means are the run's summary.

``sink.should_stop()`` is asked after every training episode; training then ends at once and the
final evaluation reports the partial result. SB3's on-policy learners (``ppo``, ``ppo_lstm``)
collect whole rollouts, so their budget is rounded up to a multiple of ``n_steps``.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.utils import set_random_seed

from worker.agents.base import Agent, AgentContext, StepReport
from worker.agents.registry import LearnedTriggerPolicy, build_agent, checkpoint_suffix, load_agent
from worker.config import RANDOM_EVALUATION_SEED_OFFSET, RunConfig
from worker.sink import (
    EpisodeRecord,
    EvaluationRecord,
    RunResult,
    TrainingSink,
    summarize_episodes,
)

TORCH_THREADS_PER_PROCESS = 1  # runs are parallelised across processes, not inside one
FINAL_MODEL_NAME = "final_model"
BEST_MODEL_NAME = "best_model"


@dataclass
class _EpisodeTally:
    reward_sum: float = 0.0
    triggers: int = 0
    stage_cost_dt_sum: float = 0.0
    length: int = 0

    def add(self, report: StepReport, dt_s: float) -> None:
        self.reward_sum += report.reward
        # The env reports the executed trigger (its first step is always a forced solve).
        self.triggers += int(report.info.get("a", report.action) == 1)
        self.stage_cost_dt_sum += float(report.info.get("stage_cost", 0.0)) * dt_s
        self.length += 1


@dataclass
class _TrainingMonitor:
    """The StepHook: episode records, periodic evaluation, best checkpoint, stop requests."""

    config: RunConfig
    sink: TrainingSink
    agent: Agent
    eval_env: Any
    output_dir: Path | None
    steps: int = 0
    episodes: int = 0
    stopped: bool = False
    best_return: float = -np.inf
    best_path: Path | None = None
    tally: _EpisodeTally = field(default_factory=_EpisodeTally)

    def on_step(self, report: StepReport) -> bool:
        self.steps += 1
        self.tally.add(report, self.config.scenario.dt_s)
        if not report.done:
            return True
        self._finish_episode()
        if self.sink.should_stop():
            self.stopped = True
            self.sink.log(f"stop requested: ending training after episode {self.episodes}")
            return False
        return True

    def _finish_episode(self) -> None:
        tally, self.tally = self.tally, _EpisodeTally()
        self.sink.episode_finished(
            EpisodeRecord(
                episode=self.episodes,
                env_step=self.steps,
                train_return=tally.reward_sum,
                # As evaluate() defines it: triggers per step actually taken.
                A_f=tally.triggers / max(1, tally.length),
                E_mpc=tally.stage_cost_dt_sum,
                length=tally.length,
            )
        )
        self.episodes += 1
        self.sink.progress(min(1.0, self.steps / self.config.total_steps))
        last_episode = self.steps >= self.config.total_steps  # the final evaluation follows
        if self.episodes % self.config.eval_every_episodes == 0 and not last_episode:
            self.evaluate_periodically()

    def evaluate_periodically(self) -> None:
        from worker.empc.evaluation import evaluate

        result = evaluate(
            LearnedTriggerPolicy(self.agent),
            self.config,
            episodes=1,
            seed=self.config.seed,
            env=self.eval_env,
        )
        one = result.episodes[0]
        self.sink.evaluation_finished(
            EvaluationRecord(
                episode=self.episodes - 1,
                env_step=self.steps,
                eval_return=one.return_,
                cost=one.cost,
                A_f=one.A_f,
                E_mpc=one.E_mpc,
                mpc_solves=one.mpc_solves,
                mpc_time_s=one.mpc_time_s,
                trace=one.trace,
            )
        )
        self.sink.log(
            f"evaluation after episode {self.episodes}: return {one.return_:.4f}, A_f {one.A_f:.3f}, "
            f"E_mpc {one.E_mpc:.4f}"
        )
        self.consider_best(one.return_)

    def consider_best(self, eval_return: float) -> None:
        if eval_return > self.best_return:
            self.best_return = eval_return
            if self.output_dir is not None:
                self.best_path = save_checkpoint(
                    self.agent, self.config.algorithm, self.output_dir, BEST_MODEL_NAME
                )


def save_checkpoint(agent: Agent, algorithm: str, output_dir: Path, name: str) -> Path:
    """Save atomically: a half-written checkpoint never has the final name."""
    output_dir.mkdir(parents=True, exist_ok=True)
    suffix = checkpoint_suffix(algorithm)
    final_path = output_dir / f"{name}{suffix}"
    partial_path = output_dir / f"{name}.partial{suffix}"
    agent.save(partial_path)
    os.replace(partial_path, final_path)
    return final_path


def agent_context(config: RunConfig, env: Any) -> AgentContext:
    return AgentContext(
        env=env,
        hyperparameters=config.typed_hyperparameters(),
        seed=config.seed,
        episode_steps=config.scenario.steps_per_episode,
    )


def load_trained_policy(config: RunConfig, checkpoint: Path) -> LearnedTriggerPolicy:
    """The greedy trigger policy of a checkpoint written by ``train_learned`` for ``config``."""
    from worker.empc.env import EventTriggeredMPCEnv

    return LearnedTriggerPolicy(
        load_agent(
            config.algorithm, checkpoint, agent_context(config, EventTriggeredMPCEnv(config))
        )
    )


def final_evaluation(config: RunConfig, agent: Agent, env: Any) -> list[Any]:
    """Episodes of the final evaluation: deterministic ones, then randomised-start ones."""
    from worker.empc.evaluation import evaluate

    policy = LearnedTriggerPolicy(agent)
    episodes = list(
        evaluate(policy, config, episodes=config.eval_episodes, seed=config.seed, env=env).episodes
    )
    if config.eval_random_episodes:
        randomised = evaluate(
            policy,
            config,
            episodes=config.eval_random_episodes,
            seed=config.seed + RANDOM_EVALUATION_SEED_OFFSET,
            randomize_initial_state=True,
            env=env,
        )
        episodes += list(randomised.episodes)
    return episodes


def train_learned(
    config: RunConfig, sink: TrainingSink, *, output_dir: Path | None = None
) -> RunResult:
    """Train ``config.algorithm``, evaluate it, save final and best checkpoints under ``output_dir``."""
    from worker.empc.env import EventTriggeredMPCEnv

    started = time.perf_counter()
    th.set_num_threads(TORCH_THREADS_PER_PROCESS)
    set_random_seed(config.seed)
    env = EventTriggeredMPCEnv(config)
    eval_env = EventTriggeredMPCEnv(config)
    agent = build_agent(config.algorithm, agent_context(config, env))
    monitor = _TrainingMonitor(config, sink, agent, eval_env, output_dir)
    sink.log(
        f"training {config.algorithm} for {config.total_steps} env steps (rho_c={config.rho_c}, seed={config.seed})"
    )
    agent.learn(config.total_steps, monitor.on_step)

    episodes = final_evaluation(config, agent, eval_env)
    first = episodes[0]
    summary = summarize_episodes(episodes)
    sink.evaluation_finished(
        EvaluationRecord(
            episode=max(0, monitor.episodes - 1),
            env_step=monitor.steps,
            eval_return=summary["return"],
            cost=summary["cost"],
            A_f=summary["A_f"],
            E_mpc=summary["E_mpc"],
            mpc_solves=round(summary["mpc_solves"]),
            mpc_time_s=summary["mpc_time_s"],
            trace=first.trace,
        )
    )
    artifacts: dict[str, str] = {}
    if output_dir is not None:
        final_path = save_checkpoint(agent, config.algorithm, output_dir, FINAL_MODEL_NAME)
        # The final model competes for "best" on its deterministic evaluation, like every other.
        monitor.consider_best(first.return_)
        best_path = monitor.best_path or final_path
        artifacts = {"final": str(final_path), "best": str(best_path)}
    if not monitor.stopped:
        sink.progress(1.0)
    summary["wall_time_s"] = time.perf_counter() - started
    sink.log(
        f"finished after {monitor.steps} steps / {monitor.episodes} episodes: return {summary['return']:.4f}, "
        f"A_f {summary['A_f']:.3f}, E_mpc {summary['E_mpc']:.4f}"
    )
    return RunResult(summary=summary, artifacts=artifacts, stopped_early=monitor.stopped)
