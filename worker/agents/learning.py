"""Training driver of the learned trigger policies: ``train_learned(config, sink)``.

Builds the eMPC env and the agent from the ``RunConfig``, trains for ``config.total_steps`` env
steps, reports each training episode, evaluates the policy every ``config.eval_every_episodes``
episodes on a separate env (one x0 episode for the training curve and, with validation starts,
their mean cost), keeps the checkpoint with the lowest validation cost as "best", and ends with a
final evaluation of the final and the best model on every set (x0, randomised, validation, test;
``worker.empc.evaluation.run_final_evaluation``). Actions follow
``config.evaluation.action_selection`` (sampled for PPO and SAC under "auto").

``sink.should_stop()`` is asked after every training episode; training then ends at once and the
final evaluation reports the partial result. SB3's on-policy learners (``ppo``, ``ppo_lstm``)
collect whole rollouts, so their budget is rounded up to a multiple of ``n_steps``.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.utils import set_random_seed

from worker.agents.base import Agent, AgentContext, StepReport
from worker.agents.registry import LearnedTriggerPolicy, build_agent, checkpoint_suffix, load_agent
from worker.config import RunConfig
from worker.config.sink import (
    MODEL_BEST,
    MODEL_FINAL,
    SET_VALIDATION,
    SET_X0,
    EpisodeRecord,
    EvaluationRecord,
    RunResult,
    TrainingSink,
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
    checkpoint_dir: Path
    steps: int = 0
    episodes: int = 0
    stopped: bool = False
    best_validation_cost: float = np.inf
    best_env_step: int | None = None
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
                # As evaluate() defines it (eq. 15): triggers over the episode's T_e steps.
                A_f=tally.triggers / self.config.scenario.steps_per_episode,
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
        """One x0 episode (the training curve and trace) and, with validation starts, their
        mean cost: the only thing checkpoint selection looks at."""
        from worker.empc.evaluation import evaluate_set

        policy = evaluation_policy(self.config, self.agent)
        one = evaluate_set(policy, self.config, SET_X0, self.eval_env, count=1)[0]
        validation_cost = None
        if self.config.evaluation.validation_starts:
            validation = evaluate_set(policy, self.config, SET_VALIDATION, self.eval_env)
            validation_cost = float(np.mean([episode.cost for episode in validation]))
        self.sink.evaluation_finished(
            EvaluationRecord.of(
                one,
                episode=self.episodes - 1,
                env_step=self.steps,
                trace=one.trace,
                validation_cost=validation_cost,
            )
        )
        validation_text = (
            "" if validation_cost is None else f", validation cost {validation_cost:.4f}"
        )
        self.sink.log(
            f"evaluation after episode {self.episodes}: return {one.return_:.4f}, A_f {one.A_f:.3f}, "
            f"E_mpc {one.E_mpc:.4f}{validation_text}"
        )
        if validation_cost is not None:
            self.consider_best(validation_cost)

    def consider_best(self, validation_cost: float) -> None:
        """Keep the checkpoint with the lowest validation cost so far (ties: the earlier one)."""
        if validation_cost < self.best_validation_cost:
            self.best_validation_cost = validation_cost
            self.best_env_step = self.steps
            self.best_path = save_checkpoint(
                self.agent, self.config.algorithm, self.checkpoint_dir, BEST_MODEL_NAME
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
        normalize_observations=config.observation.normalize,
    )


def evaluation_policy(config: RunConfig, agent: Agent) -> LearnedTriggerPolicy:
    """``agent`` as the trigger policy evaluation uses: the config's resolved action selection."""
    return LearnedTriggerPolicy(agent, config.action_selection, seed=config.seed)


def load_trained_policy(config: RunConfig, checkpoint: Path) -> LearnedTriggerPolicy:
    """The evaluation policy of a checkpoint written by ``train_learned`` for ``config``."""
    from worker.empc.env import EventTriggeredMPCEnv

    agent = load_agent(
        config.algorithm, checkpoint, agent_context(config, EventTriggeredMPCEnv(config))
    )
    return evaluation_policy(config, agent)


def _final_result(
    config: RunConfig,
    sink: TrainingSink,
    policies: dict[str, Any],
    env: Any,
    *,
    episode: int,
    env_step: int,
) -> tuple[dict[str, float], dict[str, Any], list[Any]]:
    """Run the final evaluation of ``policies``, report it, return (summary, JSON, episodes)."""
    from worker.empc.evaluation import run_final_evaluation

    evaluation = run_final_evaluation(policies, config, env)
    summary = evaluation.summary()
    sink.evaluation_finished(
        EvaluationRecord.of(
            summary,
            episode=episode,
            env_step=env_step,
            trace=evaluation.first_trace(),
            validation_cost=summary.get("validation_cost"),
        )
    )
    return summary, evaluation.description(), evaluation.records()


def train_learned(
    config: RunConfig, sink: TrainingSink, *, output_dir: Path | None = None
) -> RunResult:
    """Train ``config.algorithm``, evaluate it, save final and best checkpoints under ``output_dir``.

    "best" is the checkpoint with the lowest mean cost on the validation starts among the
    periodic evaluations (and the final model); without validation starts nothing is selected
    and "best" is the final model. Both are scored on every evaluation set. Without
    ``output_dir`` the checkpoints live in a temporary directory for the run's duration.
    """
    with tempfile.TemporaryDirectory(prefix="empc-checkpoints-") as scratch:
        return _train_learned(config, sink, output_dir, Path(scratch))


def _train_learned(
    config: RunConfig, sink: TrainingSink, output_dir: Path | None, scratch: Path
) -> RunResult:
    from worker.empc.env import EventTriggeredMPCEnv

    started = time.perf_counter()
    th.set_num_threads(TORCH_THREADS_PER_PROCESS)
    set_random_seed(config.seed)
    # The training env applies reward_scale and train_initial_state_noise; evaluation never.
    env = EventTriggeredMPCEnv(config, training=True)
    eval_env = EventTriggeredMPCEnv(config)
    agent = build_agent(config.algorithm, agent_context(config, env))
    checkpoint_dir = output_dir if output_dir is not None else scratch
    monitor = _TrainingMonitor(config, sink, agent, eval_env, checkpoint_dir)
    guard = config.guard
    sink.log(
        f"training {config.algorithm} for {config.total_steps} env steps (rho_c={config.rho_c}, "
        f"seed={config.seed}, evaluation actions: {config.action_selection}, observation: "
        f"{config.observation.kind}{' normalised' if config.observation.normalize else ''}"
        + (
            f", guard: k>={guard.max_steps_since_event}, |e|>={guard.max_tracking_error_m}"
            if guard.enabled
            else ""
        )
        + ")"
    )
    agent.learn(config.total_steps, monitor.on_step)

    final_path = save_checkpoint(agent, config.algorithm, checkpoint_dir, FINAL_MODEL_NAME)
    policies: dict[str, Any] = {MODEL_FINAL: evaluation_policy(config, agent)}
    if config.evaluation.validation_starts:
        # The final model competes for "best" on the validation starts, like every other.
        from worker.empc.evaluation import evaluate_set

        validation = evaluate_set(policies[MODEL_FINAL], config, SET_VALIDATION, eval_env)
        monitor.consider_best(float(np.mean([episode.cost for episode in validation])))
        assert monitor.best_path is not None
        policies[MODEL_BEST] = load_trained_policy(config, monitor.best_path)
    summary, evaluation, episodes = _final_result(
        config,
        sink,
        policies,
        eval_env,
        episode=max(0, monitor.episodes - 1),
        env_step=monitor.steps,
    )
    evaluation["best_env_step"] = monitor.best_env_step
    evaluation["learner_path"] = agent.learner_path()
    training = agent.training_summary()  # imitation: what its teacher cost, apart
    if training:  # in the evaluation JSON: a learner's summary keys are the same for every one
        evaluation["training"] = training
    artifacts: dict[str, str] = {}
    if output_dir is not None:
        best_path = monitor.best_path or final_path
        artifacts = {"final": str(final_path), "best": str(best_path)}
    if not monitor.stopped:
        sink.progress(1.0)
    summary["wall_time_s"] = time.perf_counter() - started
    sink.log(
        f"finished after {monitor.steps} steps / {monitor.episodes} episodes: return {summary['return']:.4f}, "
        f"A_f {summary['A_f']:.3f}, E_mpc {summary['E_mpc']:.4f}"
    )
    return RunResult(
        summary=summary,
        artifacts=artifacts,
        stopped_early=monitor.stopped,
        evaluation=evaluation,
        evaluation_episodes=episodes,
    )


def reevaluate(config: RunConfig, sink: TrainingSink) -> RunResult:
    """Evaluate another run's stored checkpoints (``config.reevaluation``) under ``config``'s
    evaluation settings; trains nothing and writes no checkpoint."""
    from worker.empc.env import EventTriggeredMPCEnv

    source = config.reevaluation
    if source is None:
        raise ValueError("reevaluation: not set; nothing to re-evaluate")
    started = time.perf_counter()
    th.set_num_threads(TORCH_THREADS_PER_PROCESS)
    set_random_seed(config.seed)
    policies: dict[str, Any] = {}
    for model in (MODEL_FINAL, MODEL_BEST):
        path = source.checkpoints.get(model)
        if path is not None:
            if not Path(path).is_file():
                raise FileNotFoundError(f"reevaluation.checkpoints.{model}: no file {path}")
            policies[model] = load_trained_policy(config, Path(path))
    if MODEL_FINAL not in policies:
        raise ValueError("reevaluation.checkpoints: the final checkpoint is required")
    sink.log(
        f"re-evaluating run {source.source_run_id} ({', '.join(policies)}; evaluation actions: "
        f"{config.action_selection})"
    )
    summary, evaluation, episodes = _final_result(
        config, sink, policies, EventTriggeredMPCEnv(config), episode=0, env_step=0
    )
    sink.progress(1.0)
    summary["wall_time_s"] = time.perf_counter() - started
    return RunResult(summary=summary, evaluation=evaluation, evaluation_episodes=episodes)
