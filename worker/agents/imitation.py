"""``imitation``: a trigger policy trained by DAgger to imitate a teacher (beyond the paper).

The teacher is a ``lookahead`` trigger (plant or nominal model, its passes, horizon and base
rule) or a base rule alone (``teacher.kind = base_rule``: a period, a threshold or a guarded
threshold). Training (Ross, Gordon and Bagnell 2011):

1. Iteration i runs ``episodes_per_iteration`` episodes on the training env. At every step the
   teacher labels the state the env is in with its choice; the env then executes the teacher's
   choice with probability ``beta_i`` and the student's greedy choice otherwise (beta moves
   linearly from ``beta_initial`` to ``beta_final`` over ``beta_decay_iterations``).
2. The labelled states are aggregated over all iterations (at most ``max_samples``, oldest
   dropped) and the student MLP is refitted on them by cross-entropy (``epochs`` passes of
   shuffled minibatches, Adam), continuing from its previous weights.

The budget (``total_steps``) counts the env steps the student's rollouts take, as for every
learner; the teacher's simulated steps (a lookahead's rollouts) are reported apart
(``training_summary``: the ``training`` entry of the run's evaluation JSON). A refit closes every iteration and the budget's last step, so the
training monitor's evaluations at an episode end see the latest fit. At run time the policy is
the MLP alone: one forward pass, no simulation.

With the guard the executed action of a guard-forced step is the env's; the label is still the
teacher's choice at that state (what a policy should ask for there).
"""

from __future__ import annotations

import itertools
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from torch import nn

from worker.agents.base import Agent, AgentContext, StepHook, StepReport
from worker.agents.networks import adam, mlp
from worker.agents.normalization import load_normalizer
from worker.config.algorithms import ImitationHyperparameters, TeacherHyperparameters
from worker.empc.triggers import PeriodicTrigger, ThresholdTrigger, TriggerPolicy


def teacher_policy(teacher: TeacherHyperparameters) -> TriggerPolicy:
    """The trigger policy that labels the visited states."""
    if teacher.kind == "lookahead":
        # Imported here: it builds the C rollout, which only a lookahead teacher needs.
        from worker.empc.lookahead import LookaheadTrigger, lookahead_rule

        return LookaheadTrigger(lookahead_rule(teacher))
    if teacher.base_rule == "periodic":
        return PeriodicTrigger(teacher.base_period_steps)
    return ThresholdTrigger(teacher.base_variant, teacher.base_threshold, teacher.base_max_steps)


def beta_at(hp: ImitationHyperparameters, iteration: int) -> float:
    """Probability that the teacher acts at DAgger iteration ``iteration`` (0-based)."""
    fraction = min(1.0, iteration / hp.beta_decay_iterations)
    return hp.beta_initial + fraction * (hp.beta_final - hp.beta_initial)


class ImitationAgent(Agent):
    """The DAgger student: an MLP over the observation with one logit per action."""

    algorithm = "imitation"
    checkpoint_suffix = ".pt"

    def __init__(self, context: AgentContext) -> None:
        hp: ImitationHyperparameters = context.hyperparameters
        self.hp = hp
        self.env = context.env
        self.seed = context.seed
        self.observation_size = context.observation_size
        self.n_actions = context.n_actions
        generator_state = th.random.get_rng_state()
        th.manual_seed(context.seed)  # the initial weights depend on the seed only
        self.network: nn.Module = mlp(self.observation_size, hp.hidden_sizes, self.n_actions)
        th.random.set_rng_state(generator_state)
        self.optimizer = adam(self.network.parameters(), hp.learning_rate)
        self.shuffle = th.Generator().manual_seed(context.seed)
        self.rng = np.random.default_rng(context.seed)  # the beta draws
        self.normalizer = context.observation_normalizer()
        self.teacher = teacher_policy(hp.teacher)
        self.observations: list[np.ndarray] = []  # raw: normalised with the stats of each refit
        self.labels: list[int] = []
        self.iterations = 0  # refits done
        self.teacher_seconds = 0.0
        self.teacher_actions = 0  # student steps executed with the teacher's choice (beta)
        self.last_loss = float("nan")

    # --- acting ---------------------------------------------------------------------------

    def _logits(self, observations: np.ndarray) -> th.Tensor:
        return self.network(
            th.as_tensor(observations, dtype=th.float32).reshape(-1, self.observation_size)
        )

    def predict(self, observation: np.ndarray, state: Any) -> tuple[int, Any]:
        with th.inference_mode():
            return int(self._logits(observation).argmax(dim=1).item()), None

    def _student_action(self, observation: np.ndarray, needed: bool = True) -> int:
        """The student's greedy choice during training (only when it acts: it keeps no state)."""
        return self.predict(self.prepare_observation(observation), None)[0] if needed else 0

    # --- training -------------------------------------------------------------------------

    def _label(self, observation: np.ndarray, info: dict[str, Any]) -> int:
        started = time.perf_counter()
        label = int(self.teacher.act(observation, info))
        self.teacher_seconds += time.perf_counter() - started
        self.observations.append(np.asarray(observation, dtype=np.float32).reshape(-1).copy())
        self.labels.append(label)
        self._keep_sample_limit()
        return label

    def _keep_sample_limit(self) -> None:
        """At most ``max_samples`` labels: the oldest one goes as each new one comes."""
        if len(self.labels) > self.hp.max_samples:
            del self.observations[0], self.labels[0]

    def _start_episode(self, seed: int | None) -> tuple[np.ndarray, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed)
        bind_env = getattr(self.teacher, "bind_env", None)
        if callable(bind_env):
            bind_env(self.env)
        self.teacher.reset()
        if self.normalizer is not None:
            self.normalizer.update(observation)
        return observation, info

    def refit(self) -> None:
        """Cross-entropy on every labelled state so far: ``epochs`` passes of minibatches."""
        if not self.labels:
            return
        raw = np.stack(self.observations)
        inputs = raw if self.normalizer is None else self.normalizer.normalize(raw)
        x = th.as_tensor(np.asarray(inputs, dtype=np.float32))
        y = th.as_tensor(np.asarray(self.labels, dtype=np.int64))
        batch = self.hp.batch_size
        for _ in range(self.hp.epochs):
            order = th.randperm(len(y), generator=self.shuffle)
            for start in range(0, len(y), batch):
                rows = order[start : start + batch]
                loss = F.cross_entropy(self.network(x[rows]), y[rows])
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                self.last_loss = float(loss.item())
        self.iterations += 1

    def learn(self, total_steps: int, on_step: StepHook) -> None:
        steps = episode = 0
        per_iteration = self.hp.episodes_per_iteration
        while steps < total_steps:
            beta = beta_at(self.hp, episode // per_iteration)
            observation, info = self._start_episode(self.seed if steps == 0 else None)
            done = False
            while not done and steps < total_steps:
                label = self._label(observation, info)
                by_teacher = self.rng.random() < beta
                self.teacher_actions += int(by_teacher)
                student = self._student_action(observation, needed=not by_teacher)
                action = label if by_teacher else student
                observation, reward, terminated, truncated, info = self.env.step(action)
                if self.normalizer is not None:
                    self.normalizer.update(observation)
                steps += 1
                done = bool(terminated or truncated)
                if (done and (episode + 1) % per_iteration == 0) or steps >= total_steps:
                    self.refit()
                unscaled = float(info.get("unscaled_reward", reward))
                if not on_step(StepReport(action=action, reward=unscaled, done=done, info=info)):
                    return
            episode += 1

    def training_summary(self) -> dict[str, float]:
        """DAgger's bookkeeping: iterations, labelled states and what the teacher cost."""
        stats = getattr(self.teacher, "decision_stats", None)
        simulated = float(getattr(self.teacher, "simulated_steps", 0))
        summary = {
            "imitation_iterations": float(self.iterations),
            "imitation_labelled_states": float(len(self.labels)),
            "imitation_teacher_actions": float(self.teacher_actions),
            "imitation_teacher_simulated_steps": simulated,
            "imitation_teacher_seconds": self.teacher_seconds,
        }
        if np.isfinite(self.last_loss):  # no refit yet: no loss
            summary["imitation_final_loss"] = self.last_loss
        if callable(stats):
            summary["imitation_teacher_ms_per_decision"] = stats()["lookahead_ms_per_decision"]
        return summary

    # --- checkpoints ----------------------------------------------------------------------

    def save(self, path: Path) -> None:
        saved: dict[str, Any] = {
            "algorithm": self.algorithm,
            "network": self.network.state_dict(),
            "iterations": self.iterations,
        }
        if self.normalizer is not None:
            saved["observation_normalizer"] = self.normalizer.state()
        th.save(saved, path)

    @classmethod
    def load(cls, path: Path, context: AgentContext) -> ImitationAgent:
        saved = th.load(path, map_location="cpu", weights_only=True)
        agent = cls(context)
        agent.network.load_state_dict(saved["network"])
        agent.iterations = int(saved["iterations"])
        agent.normalizer = load_normalizer(saved.get("observation_normalizer"))
        return agent


class StudentLSTM(nn.Module):
    """FC layers (ReLU), then an LSTM, then one logit per action."""

    def __init__(self, inputs: int, hidden_sizes: list[int], lstm_size: int, actions: int) -> None:
        super().__init__()
        self.body = mlp(inputs, hidden_sizes)
        self.lstm = nn.LSTM(hidden_sizes[-1], lstm_size, batch_first=True)
        self.head = nn.Linear(lstm_size, actions)

    def forward(
        self, x: th.Tensor, state: tuple[th.Tensor, th.Tensor] | None = None
    ) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        """``x`` (batch, time, inputs) -> logits (batch, time, actions) and the LSTM state."""
        out, state = self.lstm(self.body(x), state)
        return self.head(out), state


class RecurrentImitationAgent(ImitationAgent):
    """The DAgger student with an LSTM (``lstm_size``): it acts with the state carried through
    the episode and is refitted on whole episodes (truncated at the budget's end), by
    cross-entropy at every step, the episodes padded and the padding masked."""

    def __init__(self, context: AgentContext) -> None:
        super().__init__(context)
        hp = self.hp
        assert hp.lstm_size is not None
        generator_state = th.random.get_rng_state()
        th.manual_seed(context.seed)
        self.network = StudentLSTM(
            self.observation_size, list(hp.hidden_sizes), hp.lstm_size, self.n_actions
        )
        th.random.set_rng_state(generator_state)
        self.optimizer = adam(self.network.parameters(), hp.learning_rate)
        self.episode_starts: list[int] = []  # index of each episode's first label
        self._rollout_state: Any = None

    def initial_state(self) -> Any:
        return None  # the LSTM's zero state

    def predict(self, observation: np.ndarray, state: Any) -> tuple[int, Any]:
        x = th.as_tensor(observation, dtype=th.float32).reshape(1, 1, self.observation_size)
        with th.inference_mode():
            logits, state = self.network(x, state)
        return int(logits[0, -1].argmax().item()), state

    def _student_action(self, observation: np.ndarray, needed: bool = True) -> int:
        # Every step moves the student's state, whoever acts.
        action, self._rollout_state = self.predict(
            self.prepare_observation(observation), self._rollout_state
        )
        return action

    def _start_episode(self, seed: int | None) -> tuple[np.ndarray, dict[str, Any]]:
        self._rollout_state = None
        self.episode_starts.append(len(self.labels))
        return super()._start_episode(seed)

    def _keep_sample_limit(self) -> None:
        """Labels are kept by whole episodes: ``refit`` drops the oldest ones
        (``_drop_oldest_episodes``), never a single label."""

    def _drop_oldest_episodes(self) -> None:
        """At most ``max_samples`` labels, dropping whole episodes (the newest is kept)."""
        while len(self.episode_starts) > 1 and len(self.labels) > self.hp.max_samples:
            cut = self.episode_starts[1]
            del self.observations[:cut], self.labels[:cut]
            self.episode_starts = [start - cut for start in self.episode_starts[1:]]

    def refit(self) -> None:
        """Cross-entropy at every step of every stored episode: ``epochs`` passes over
        minibatches of ``max(1, batch_size // longest episode)`` episodes."""
        self._drop_oldest_episodes()
        if not self.labels:
            return
        raw = np.stack(self.observations)
        inputs = np.asarray(
            raw if self.normalizer is None else self.normalizer.normalize(raw), dtype=np.float32
        )
        bounds = [*self.episode_starts, len(self.labels)]
        lengths = [end - start for start, end in itertools.pairwise(bounds)]
        longest = max(lengths)
        x = th.zeros((len(lengths), longest, self.observation_size))
        y = th.zeros((len(lengths), longest), dtype=th.int64)
        mask = th.zeros((len(lengths), longest), dtype=th.bool)
        labels = np.asarray(self.labels, dtype=np.int64)
        for row, (start, length) in enumerate(zip(bounds, lengths, strict=False)):
            x[row, :length] = th.as_tensor(inputs[start : start + length])
            y[row, :length] = th.as_tensor(labels[start : start + length])
            mask[row, :length] = True
        batch = max(1, self.hp.batch_size // longest)
        for _ in range(self.hp.epochs):
            order = th.randperm(len(lengths), generator=self.shuffle)
            for first in range(0, len(lengths), batch):
                rows = order[first : first + batch]
                logits, _ = self.network(x[rows])
                chosen = mask[rows]
                loss = F.cross_entropy(logits[chosen], y[rows][chosen])
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                self.last_loss = float(loss.item())
        self.iterations += 1


def build_imitation_agent(context: AgentContext) -> ImitationAgent:
    """The MLP student, or the LSTM one with ``lstm_size``."""
    hp: ImitationHyperparameters = context.hyperparameters
    return ImitationAgent(context) if hp.lstm_size is None else RecurrentImitationAgent(context)


def load_imitation_agent(path: Path, context: AgentContext) -> Agent:
    hp: ImitationHyperparameters = context.hyperparameters
    cls = ImitationAgent if hp.lstm_size is None else RecurrentImitationAgent
    return cls.load(path, context)
