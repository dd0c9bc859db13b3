"""The speed-ups of discrete SAC, recurrent PPO and LSTD-Q compute what the code before them did.

Each test keeps a reference copy of the slow implementation (the code as it was before the
speed-up) and checks that the fast one gives the same result: bit for bit for SAC and recurrent
PPO (same seeded actions, same parameters after training), and to float tolerance for LSTD-Q
(its solve sums the same products in a different order), with the same seeded actions.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
import torch as th
import torch.nn.functional as F
from sb3_contrib import RecurrentPPO

from tests.agents.standin_env import StandInTriggerEnv
from worker.agents.base import AgentContext, StepReport, Transition
from worker.agents.ddqn import DoubleDQN, double_q_targets
from worker.agents.discrete_sac import DiscreteSAC
from worker.agents.lean_recurrent_ppo import LEAN_ROLLOUTS, LeanRecurrentPPO, LeanRolloutForward
from worker.agents.lstdq import LSTDQ, IncrementalLSTDQ, greedy_actions, lstdq_solve
from worker.agents.networks import FunctionalMLP, LeanFusedAdam, adam, clip_grad_norm_, mlp
from worker.agents.prioritized_replay import PrioritizedReplayBuffer
from worker.agents.recurrent_ddqn import RecurrentDDQN
from worker.agents.sb3_ddqn import DDQNAgent, PrioritizedDDQNAgent
from worker.agents.sb3_recurrent_ppo import RecurrentPPOAgent
from worker.config.algorithms import validate_hyperparameters

EPISODE_STEPS = 20
LEAN_UPDATE_PATH = "lean update (functional forwards, autograd.grad, fused Adam kernel), eager"


def _context(algorithm: str, seed: int = 0, **hyperparameters: Any) -> AgentContext:
    hp = validate_hyperparameters(algorithm, hyperparameters)
    return AgentContext(StandInTriggerEnv(episode_steps=EPISODE_STEPS), hp, seed, EPISODE_STEPS)


def _collect(agent: Any, steps: int) -> list[StepReport]:
    reports: list[StepReport] = []

    def hook(report: StepReport) -> bool:
        reports.append(report)
        return True

    agent.learn(steps, hook)
    return reports


# --- discrete SAC ---------------------------------------------------------------------------


class ReferenceSAC(DiscreteSAC):
    """Discrete SAC as it was before the speed-up: module forwards under no_grad, three
    ``torch.optim.Adam(fused=True)`` optimisers stepped after ``backward()``, a Python loop for
    the Polyak update."""

    def __init__(self, context: AgentContext) -> None:
        super().__init__(context)
        lr = self.hp.learning_rate
        self.reference_actor_optimizer = adam(self.actor.parameters(), lr)
        self.reference_critic_optimizer = adam(self.critics.parameters(), lr)
        self.reference_alpha_optimizer = adam([self.log_alpha], lr)

    def _sample_action(self, observation: np.ndarray) -> int:
        if self.steps < self.hp.learning_starts:
            return int(self.rng.integers(self.n_actions))
        with th.no_grad():
            logits = self.actor(
                th.as_tensor(np.asarray(observation, dtype=np.float32)).reshape(1, -1)
            )
            probabilities = F.softmax(logits, dim=1).reshape(-1).numpy().astype(np.float64)
        return int(self.rng.choice(self.n_actions, p=probabilities / probabilities.sum()))

    def critic_targets_for(
        self, rewards: th.Tensor, next_obs: th.Tensor, dones: th.Tensor
    ) -> th.Tensor:
        with th.no_grad():
            next_log_pi = F.log_softmax(self.actor(next_obs), dim=1)
            next_q = th.min(self.critic_targets[0](next_obs), self.critic_targets[1](next_obs))
            soft_value = (next_log_pi.exp() * (next_q - self.alpha * next_log_pi)).sum(
                dim=1, keepdim=True
            )
            return rewards + (1.0 - dones) * self.hp.gamma * soft_value

    def _update(self, batch: tuple[th.Tensor, ...], *, with_stats: bool) -> dict[str, float] | None:
        obs, actions, rewards, next_obs, dones = batch
        targets = self.critic_targets_for(rewards, next_obs, dones)
        critic_loss = sum(
            F.mse_loss(critic(obs).gather(1, actions), targets) for critic in self.critics
        )
        self.reference_critic_optimizer.zero_grad()
        critic_loss.backward()  # type: ignore[union-attr]
        self.reference_critic_optimizer.step()

        log_pi = F.log_softmax(self.actor(obs), dim=1)
        pi = log_pi.exp()
        with th.no_grad():
            q = th.min(self.critics[0](obs), self.critics[1](obs))
        actor_loss = (pi * (self.alpha * log_pi - q)).sum(dim=1).mean()
        self.reference_actor_optimizer.zero_grad()
        actor_loss.backward()
        self.reference_actor_optimizer.step()

        entropy = -(pi.detach() * log_pi.detach()).sum(dim=1)
        alpha_loss = (self.log_alpha * (entropy - self.target_entropy)).mean()
        self.reference_alpha_optimizer.zero_grad()
        alpha_loss.backward()
        self.reference_alpha_optimizer.step()

        with th.no_grad():
            for target, source in zip(
                self.critic_targets.parameters(), self.critics.parameters(), strict=True
            ):
                target.mul_(1.0 - self.hp.tau).add_(self.hp.tau * source)
        self.updates += 1
        return None


def _sac_state(agent: DiscreteSAC) -> dict[str, np.ndarray]:
    state = {
        f"{name}.{key}": value.detach().numpy().copy()
        for name, module in (
            ("actor", agent.actor),
            ("critics", agent.critics),
            ("targets", agent.critic_targets),
        )
        for key, value in module.state_dict().items()
    }
    state["log_alpha"] = agent.log_alpha.detach().numpy().copy()
    return state


SAC_HYPERPARAMETERS = {"hidden_sizes": [32, 32], "learning_starts": 30, "batch_size": 16}


@pytest.mark.parametrize("seed", [0, 3])
def test_sac_trains_bit_for_bit_like_the_reference(seed: int) -> None:
    th.manual_seed(seed)
    fast = DiscreteSAC(_context("sac", seed, **SAC_HYPERPARAMETERS))
    th.manual_seed(seed)
    slow = ReferenceSAC(_context("sac", seed, **SAC_HYPERPARAMETERS))
    for name, value in _sac_state(slow).items():  # same initial networks
        np.testing.assert_array_equal(_sac_state(fast)[name], value)
    fast_reports = _collect(fast, 200)
    slow_reports = _collect(slow, 200)
    assert fast.updates == slow.updates == 200 - 30 + 1
    assert [r.action for r in fast_reports] == [r.action for r in slow_reports]
    assert [r.reward for r in fast_reports] == [r.reward for r in slow_reports]
    slow_state = _sac_state(slow)
    for name, value in _sac_state(fast).items():
        np.testing.assert_array_equal(value, slow_state[name], err_msg=name)
    observation = np.linspace(-1.0, 1.0, 12, dtype=np.float32)
    np.testing.assert_array_equal(
        fast.action_probabilities(observation, None)[0],
        slow.action_probabilities(observation, None)[0],
    )


def test_sac_update_statistics_are_reported_outside_training() -> None:
    agent = DiscreteSAC(_context("sac", 0, **SAC_HYPERPARAMETERS))
    batch = (
        th.zeros(8, 12),
        th.zeros(8, 1, dtype=th.long),
        th.ones(8, 1),
        th.zeros(8, 12),
        th.zeros(8, 1),
    )
    stats = agent.update(batch)
    assert set(stats) == {"critic_loss", "actor_loss", "entropy", "alpha"}
    assert agent.updates == 1


def test_lean_fused_adam_matches_torch_adam_bit_for_bit() -> None:
    th.manual_seed(0)
    network = mlp(5, [7], 3)
    copy = mlp(5, [7], 3)
    copy.load_state_dict(network.state_dict())
    extra = th.zeros(1, requires_grad=True)
    extra_copy = th.zeros(1, requires_grad=True)
    reference = adam([*copy.parameters(), extra_copy], 1e-2)
    lean = LeanFusedAdam([*network.parameters(), extra], 1e-2)
    forward = FunctionalMLP(network)
    for step in range(5):
        x = th.randn(4, 5)
        loss = forward(x).square().mean() + (extra - step).square().sum()
        lean.step(th.autograd.grad(loss, [*network.parameters(), extra]))
        reference.zero_grad()
        (copy(x).square().mean() + (extra_copy - step).square().sum()).backward()
        reference.step()
    for mine, theirs in zip(
        [*network.parameters(), extra], [*copy.parameters(), extra_copy], strict=True
    ):
        assert th.equal(mine, theirs)


# --- LSTD-Q ---------------------------------------------------------------------------------


class ReferenceLSTDQ(LSTDQ):
    """LSTD-Q as it was before the speed-up: samples in Python lists, every solve rebuilt from
    all of them by the batch ``lstdq_solve``."""

    def __init__(self, context: AgentContext) -> None:
        super().__init__(context)
        self.reference_samples: dict[str, list[Any]] = {
            k: [] for k in ("obs", "action", "reward", "next_obs", "terminated")
        }
        self.weight_history: list[np.ndarray] = []

    def _record(self, transition: Transition) -> None:
        self.reference_samples["obs"].append(transition.observation)
        self.reference_samples["action"].append(transition.action)
        self.reference_samples["reward"].append(transition.reward)
        self.reference_samples["next_obs"].append(transition.next_observation)
        self.reference_samples["terminated"].append(transition.terminated)
        self.steps += 1

    def solve(self) -> None:
        s = self.reference_samples
        self.weights = lstdq_solve(
            np.array(s["obs"]),
            np.array(s["action"]),
            np.array(s["reward"]),
            np.array(s["next_obs"]),
            np.array(s["terminated"], dtype=np.float64),
            self.weights,
            self.hp.gamma,
            self.hp.ridge,
        )
        self.weight_history.append(self.weights.copy())
        self.solves += 1


class RecordingLSTDQ(LSTDQ):
    def __init__(self, context: AgentContext) -> None:
        super().__init__(context)
        self.weight_history: list[np.ndarray] = []

    def solve(self) -> None:
        super().solve()
        self.weight_history.append(self.weights.copy())


class TerminatingStandIn(StandInTriggerEnv):
    """The stand-in with true terminals (phi' = 0) when the error runs away."""

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        observation, reward, terminated, truncated, info = super().step(action)
        return observation, reward, terminated or abs(float(observation[2])) > 1.5, truncated, info


@pytest.mark.parametrize(("seed", "terminals"), [(0, False), (1, True), (7, False)])
def test_lstdq_learns_the_weights_of_the_batch_solves(seed: int, terminals: bool) -> None:
    # Short epsilon decay and one-episode batches: many solves, greedy next actions that flip.
    hp = {"batch_episodes": 1, "exploration_steps": 300, "exploration_final_eps": 0.1}
    env = TerminatingStandIn if terminals else StandInTriggerEnv
    contexts = [
        AgentContext(
            env(episode_steps=EPISODE_STEPS),
            validate_hyperparameters("lstdq", hp),
            seed,
            EPISODE_STEPS,
        )
        for _ in range(2)
    ]
    fast, slow = RecordingLSTDQ(contexts[0]), ReferenceLSTDQ(contexts[1])
    fast_reports = _collect(fast, 1000)
    slow_reports = _collect(slow, 1000)
    assert fast.solves == slow.solves >= 1000 // EPISODE_STEPS
    assert [r.action for r in fast_reports] == [r.action for r in slow_reports]
    assert [r.reward for r in fast_reports] == [r.reward for r in slow_reports]
    for mine, theirs in zip(fast.weight_history, slow.weight_history, strict=True):
        np.testing.assert_allclose(mine, theirs, rtol=1e-5, atol=1e-9)
    stored = fast._samples
    # The incremental next-action bookkeeping really was exercised: stored samples' greedy
    # next actions changed from one solve's weights to the next.
    greedy = [greedy_actions(w, stored["next_obs"]) for w in fast.weight_history]
    assert sum(int(np.any(a != b)) for a, b in itertools.pairwise(greedy)) > 3
    np.testing.assert_array_equal(stored["action"], slow.reference_samples["action"])
    np.testing.assert_array_equal(stored["obs"], np.array(slow.reference_samples["obs"]))


def test_lstdq_incremental_sums_equal_a_batch_solve_after_growing() -> None:
    rng = np.random.default_rng(3)
    sums = IncrementalLSTDQ(observation_size=3, capacity=2)  # forces several doublings
    observations = rng.normal(size=(57, 3)).astype(np.float32)
    next_observations = rng.normal(size=(57, 3)).astype(np.float32)
    actions = rng.integers(2, size=57)
    rewards = rng.normal(size=57)
    terminated = rng.random(57) < 0.2
    weights = np.zeros(8)
    for stop in (10, 11, 30, 57, 57):
        for i in range(sums.count, stop):
            sums.add(
                observations[i],
                int(actions[i]),
                float(rewards[i]),
                next_observations[i],
                bool(terminated[i]),
            )
        expected = lstdq_solve(
            observations[:stop],
            actions[:stop],
            rewards[:stop],
            next_observations[:stop],
            terminated[:stop].astype(np.float64),
            weights,
            0.9,
            1e-5,
        )
        weights = sums.solve(weights, 0.9, 1e-5)
        np.testing.assert_allclose(weights, expected, rtol=1e-9, atol=1e-12)


# --- recurrent PPO --------------------------------------------------------------------------


class ReferenceRecurrentPPOAgent(RecurrentPPOAgent):
    """The agent as it was before the speed-up: sb3-contrib's own ``RecurrentPPO`` (module
    forwards under ``no_grad``, its rollout-buffer ``add``) behind SB3's ``DummyVecEnv`` (deep
    copies of the info dicts)."""

    model_class = RecurrentPPO
    shallow_infos = False


PPO_HYPERPARAMETERS = {
    "n_steps": 50,  # rollouts end mid-episode: the stored LSTM states carry over
    "batch_size": 25,
    "n_epochs": 2,
    "hidden_sizes": [16],
    "lstm_hidden_size": 8,
}


def _ppo_context(seed: int, normalize: bool, **hyperparameters: Any) -> AgentContext:
    hp = validate_hyperparameters("ppo_lstm", {**PPO_HYPERPARAMETERS, **hyperparameters})
    return AgentContext(
        StandInTriggerEnv(episode_steps=EPISODE_STEPS), hp, seed, EPISODE_STEPS, normalize
    )


def _ppo_state(agent: RecurrentPPOAgent) -> dict[str, np.ndarray]:
    return {k: v.detach().numpy().copy() for k, v in agent.model.policy.state_dict().items()}


@pytest.mark.parametrize(
    ("seed", "normalize", "separate"), [(0, False, False), (1, True, False), (2, True, True)]
)
def test_recurrent_ppo_trains_bit_for_bit_like_the_reference(
    seed: int, normalize: bool, separate: bool
) -> None:
    fast = RecurrentPPOAgent(_ppo_context(seed, normalize, separate_networks=separate))
    assert isinstance(fast.model, LeanRecurrentPPO)
    fast.model.policy.set_training_mode(False)
    assert LeanRolloutForward.for_policy(fast.model.policy) is not None  # the lean path runs
    fast_reports = _collect(fast, 200)
    slow = ReferenceRecurrentPPOAgent(_ppo_context(seed, normalize, separate_networks=separate))
    assert type(slow.model) is RecurrentPPO
    slow_reports = _collect(slow, 200)
    assert fast.learner_path() == f"rollouts: {LEAN_ROLLOUTS}; train(): sb3-contrib's, eager"
    assert slow.learner_path().startswith("rollouts: sb3-contrib's collect_rollouts")
    assert len(fast_reports) == len(slow_reports) == 200
    assert [r.action for r in fast_reports] == [r.action for r in slow_reports]
    assert [r.reward for r in fast_reports] == [r.reward for r in slow_reports]
    assert [r.done for r in fast_reports] == [r.done for r in slow_reports]
    assert fast_reports[-1].info.keys() == slow_reports[-1].info.keys()
    fast_buffer, slow_buffer = fast.model.rollout_buffer, slow.model.rollout_buffer
    for name in (
        "observations", "actions", "rewards", "episode_starts", "values", "log_probs",
        "advantages", "returns", "hidden_states_pi", "cell_states_pi", "hidden_states_vf",
        "cell_states_vf",
    ):  # fmt: skip
        np.testing.assert_array_equal(
            getattr(fast_buffer, name), getattr(slow_buffer, name), err_msg=name
        )
    slow_state = _ppo_state(slow)
    for name, value in _ppo_state(fast).items():
        np.testing.assert_array_equal(value, slow_state[name], err_msg=name)
    # Acting after training (evaluation's path) agrees too.
    observation = np.linspace(-1.0, 1.0, 12, dtype=np.float32)
    np.testing.assert_array_equal(
        fast.action_probabilities(observation, None)[0],
        slow.action_probabilities(observation, None)[0],
    )


# --- DDQN and DDQN with PER -----------------------------------------------------------------


class ReferenceDoubleDQN(DoubleDQN):
    """``DoubleDQN.train`` as it was before the lean update: SB3's module forwards,
    ``zero_grad``, ``backward``, ``clip_grad_norm_`` and the fused ``torch.optim.Adam``."""

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        prioritized = isinstance(self.replay_buffer, PrioritizedReplayBuffer)
        for _ in range(gradient_steps):
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = batch.discounts if batch.discounts is not None else self.gamma
            with th.no_grad():
                targets = double_q_targets(
                    self.q_net(batch.next_observations),
                    self.q_net_target(batch.next_observations),
                    batch.rewards,
                    batch.dones,
                    discounts,
                )
            current = th.gather(self.q_net(batch.observations), dim=1, index=batch.actions.long())
            per_sample = F.smooth_l1_loss(current, targets, reduction="none")
            if prioritized:
                loss = (batch.weights * per_sample).mean()  # type: ignore[union-attr]
                td_errors = (targets - current).detach().cpu().numpy().reshape(-1)
                self.replay_buffer.update_priorities(batch.indices, td_errors)  # type: ignore[union-attr]
            else:
                loss = per_sample.mean()
            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
        self._n_updates += gradient_steps


class ReferenceDDQNAgent(DDQNAgent):
    model_class = ReferenceDoubleDQN


class ReferencePrioritizedDDQNAgent(PrioritizedDDQNAgent):
    model_class = ReferenceDoubleDQN


DDQN_HYPERPARAMETERS = {
    "hidden_sizes": [16, 16],
    "learning_starts": 30,
    "batch_size": 16,
    "target_update_interval": 50,  # several target copies within the run
    "exploration_steps": 100,
    "learning_rate": 1e-2,  # large steps: gradient clipping at 10 is exercised
}


def _sb3_state(agent: Any) -> dict[str, np.ndarray]:
    policy = agent.model.policy
    state = {k: v.detach().numpy().copy() for k, v in policy.state_dict().items()}
    for index, moments in policy.optimizer.state_dict()["state"].items():
        for key, value in moments.items():
            state[f"optimizer.{index}.{key}"] = value.detach().numpy().copy()
    return state


@pytest.mark.parametrize(
    ("algorithm", "fast_class", "slow_class", "seed", "normalize"),
    [
        ("ddqn", DDQNAgent, ReferenceDDQNAgent, 0, False),
        ("ddqn", DDQNAgent, ReferenceDDQNAgent, 4, True),
        ("ddqn_per", PrioritizedDDQNAgent, ReferencePrioritizedDDQNAgent, 1, False),
        ("ddqn_per", PrioritizedDDQNAgent, ReferencePrioritizedDDQNAgent, 2, True),
    ],
)
def test_ddqn_trains_bit_for_bit_like_the_reference(
    algorithm: str, fast_class: Any, slow_class: Any, seed: int, normalize: bool
) -> None:
    def build(cls: Any) -> Any:
        hp = validate_hyperparameters(algorithm, DDQN_HYPERPARAMETERS)
        env = StandInTriggerEnv(episode_steps=EPISODE_STEPS)
        return cls(AgentContext(env, hp, seed, EPISODE_STEPS, normalize))

    fast = build(fast_class)
    assert type(fast.model) is DoubleDQN
    fast_reports = _collect(fast, 300)
    assert fast.model._lean_update is not None  # the lean path ran, and the run says so
    assert fast.learner_path() == LEAN_UPDATE_PATH
    slow = build(slow_class)
    slow_reports = _collect(slow, 300)
    assert fast.model._n_updates == slow.model._n_updates == 300 - 30
    assert [r.action for r in fast_reports] == [r.action for r in slow_reports]
    assert [r.reward for r in fast_reports] == [r.reward for r in slow_reports]
    slow_state = _sb3_state(slow)
    fast_state = _sb3_state(fast)
    assert fast_state.keys() == slow_state.keys()
    assert any(key.startswith("optimizer.") for key in fast_state)  # checkpoints keep Adam's state
    for name, value in fast_state.items():
        np.testing.assert_array_equal(value, slow_state[name], err_msg=name)
    if algorithm == "ddqn_per":
        fast_buffer, slow_buffer = fast.model.replay_buffer, slow.model.replay_buffer
        assert isinstance(fast_buffer, PrioritizedReplayBuffer)
        assert isinstance(slow_buffer, PrioritizedReplayBuffer)
        np.testing.assert_array_equal(
            fast_buffer.tree.priorities(np.arange(300)), slow_buffer.tree.priorities(np.arange(300))
        )


def test_clip_grad_norm_matches_torch_bit_for_bit() -> None:
    th.manual_seed(5)
    network = mlp(6, [9, 9], 2)
    loss = (network(th.randn(32, 6)) * 50.0).square().mean()  # a norm far above the limit
    gradients = th.autograd.grad(loss, list(network.parameters()), retain_graph=True)
    loss.backward()
    reference_norm = th.nn.utils.clip_grad_norm_(network.parameters(), 10.0)
    assert reference_norm > 10.0
    clip_grad_norm_(gradients, 10.0)
    for mine, parameter in zip(gradients, network.parameters(), strict=True):
        assert parameter.grad is not None and th.equal(mine, parameter.grad)


# --- recurrent DDQN -------------------------------------------------------------------------


class ReferenceRecurrentDDQN(RecurrentDDQN):
    """The recurrent DDQN as it was before the lean update: module forwards (acting under
    ``no_grad``), ``zero_grad``, ``backward``, ``clip_grad_norm_`` and ``torch.optim.Adam``."""

    def __init__(self, context: AgentContext, *, prioritized: bool) -> None:
        super().__init__(context, prioritized=prioritized)
        self._online = self.q_net  # type: ignore[assignment]
        self._target = self.q_target  # type: ignore[assignment]

    def _q_values(self, observation: np.ndarray, state: Any) -> tuple[np.ndarray, Any]:
        with th.no_grad():
            obs = th.as_tensor(np.asarray(observation, dtype=np.float32)).reshape(1, 1, -1)
            q, new_state = self.q_net(obs, state)
        return q.reshape(-1).numpy(), new_state

    def train_on_batch(self, batch: Any) -> float:
        loss, abs_td = self.sequence_loss(batch)
        self.optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(self.q_net.parameters(), 10.0)
        self.optimizer.step()
        self.replay.update_priorities(batch.slots, abs_td, batch.loss_mask)
        self.updates += 1
        return float(loss.item())


RECURRENT_DDQN_HYPERPARAMETERS = {
    "hidden_sizes": [16],
    "lstm_hidden_size": 8,
    "learning_starts": 40,
    "batch_size": 4,
    "sequence_length": 6,
    "burn_in": 3,
    "target_update_interval": 60,
    "exploration_steps": 100,
    "learning_rate": 1e-2,
}


def _recurrent_state(agent: RecurrentDDQN) -> dict[str, np.ndarray]:
    state = {f"q_net.{k}": v.numpy().copy() for k, v in agent.q_net.state_dict().items()}
    state |= {f"q_target.{k}": v.numpy().copy() for k, v in agent.q_target.state_dict().items()}
    for index, moments in agent.optimizer.state_dict()["state"].items():
        for key, value in moments.items():
            state[f"optimizer.{index}.{key}"] = value.detach().numpy().copy()
    return state


@pytest.mark.parametrize(("seed", "prioritized", "normalize"), [(0, False, False), (1, True, True)])
def test_recurrent_ddqn_trains_bit_for_bit_like_the_reference(
    seed: int, prioritized: bool, normalize: bool
) -> None:
    algorithm = "ddqn_lstm_per" if prioritized else "ddqn_lstm"

    def build(cls: Any) -> Any:
        hp = validate_hyperparameters(algorithm, RECURRENT_DDQN_HYPERPARAMETERS)
        env = StandInTriggerEnv(episode_steps=EPISODE_STEPS)
        return cls(AgentContext(env, hp, seed, EPISODE_STEPS, normalize), prioritized=prioritized)

    fast = build(RecurrentDDQN)
    fast_reports = _collect(fast, 300)
    assert fast.learner_path() == LEAN_UPDATE_PATH
    slow = build(ReferenceRecurrentDDQN)
    slow_reports = _collect(slow, 300)
    assert fast.updates == slow.updates == (300 - 40) // 4 + 1
    assert [r.action for r in fast_reports] == [r.action for r in slow_reports]
    assert [r.reward for r in fast_reports] == [r.reward for r in slow_reports]
    slow_state = _recurrent_state(slow)
    fast_state = _recurrent_state(fast)
    assert fast_state.keys() == slow_state.keys()
    for name, value in fast_state.items():
        np.testing.assert_array_equal(value, slow_state[name], err_msg=name)
    for name in ("hidden_h", "hidden_c", "observations", "actions"):
        np.testing.assert_array_equal(
            getattr(fast.replay, name), getattr(slow.replay, name), err_msg=name
        )
    np.testing.assert_array_equal(
        fast.replay.tree.priorities(np.arange(fast.replay.tree.capacity)),
        slow.replay.tree.priorities(np.arange(slow.replay.tree.capacity)),
    )
