"""Recurrent DDQN: sequence windows, burn-in, stored/zero hidden states, acting = training unroll."""

from __future__ import annotations

import numpy as np
import torch as th

from tests.agents.standin_env import StandInTriggerEnv
from worker.agents.base import AgentContext
from worker.agents.recurrent_ddqn import RecurrentDDQN
from worker.agents.registry import LearnedTriggerPolicy
from worker.agents.sequence_replay import SequenceReplay
from worker.config.algorithms import validate_hyperparameters

BURN_IN = 3
SEQUENCE = 4
HIDDEN = 2


def _filled_replay(lengths: list[int], prioritized: bool = False) -> SequenceReplay:
    replay = SequenceReplay(
        100, 12, 3, HIDDEN, BURN_IN, SEQUENCE, np.random.default_rng(0), prioritized=prioritized
    )
    for episode, length in enumerate(lengths):
        replay.start_episode(np.array([episode * 100, 0, 0], dtype=np.float32))
        for t in range(length):
            hidden = np.full(HIDDEN, 0.0 if t == 0 else episode * 100 + t, dtype=np.float32)
            next_observation = np.array([episode * 100 + t + 1, 0, 0], dtype=np.float32)
            replay.add(
                hidden,
                -hidden,
                action=t % 2,
                reward=float(t),
                next_observation=next_observation,
                terminated=False,
            )
    return replay


def test_windows_have_the_configured_length_and_burn_in() -> None:
    replay = _filled_replay([12, 7])
    batch = replay.sample(400)
    window = BURN_IN + SEQUENCE
    assert batch.observations.shape == (400, window + 1, 3)
    assert batch.actions.shape == batch.loss_mask.shape == (400, window)
    lengths = np.array([12, 7])
    episodes = batch.observations[:, 0, 0].astype(int) // 100
    assert set(episodes.tolist()) == {0, 1}
    for i in range(400):
        t, s = batch.train_starts[i], batch.window_starts[i]
        assert s == max(0, t - BURN_IN)
        episode_length = lengths[episodes[i]]
        # observations are the episode's steps s, s+1, ... (the first is step s's observation)
        valid = min(window + 1, episode_length + 1 - s)
        np.testing.assert_array_equal(
            batch.observations[i, :valid, 0] % 100, np.arange(s, s + valid)
        )
        # the loss covers exactly steps t .. t+SEQUENCE-1 inside the episode
        trained = np.nonzero(batch.loss_mask[i])[0] + s
        np.testing.assert_array_equal(trained, np.arange(t, min(t + SEQUENCE, episode_length)))
        # the window starts from the stored state of step s: zero at the episode start
        expected_h = 0.0 if s == 0 else episodes[i] * 100 + s
        np.testing.assert_array_equal(batch.initial_h[i], np.full(HIDDEN, expected_h))
    assert batch.train_starts.max() == 11  # every stored step can start a sequence
    assert np.all(batch.weights == 1.0)


def test_prioritized_sequences_follow_their_priorities() -> None:
    replay = _filled_replay([12, 7], prioritized=True)
    batch = replay.sample(8)
    abs_td = np.zeros((8, BURN_IN + SEQUENCE))
    replay.update_priorities(batch.slots, abs_td, batch.loss_mask)
    favourite = batch.slots[0]
    replay.tree.update(np.array([favourite]), np.array([1e6]))
    again = replay.sample(200)
    assert np.mean(again.slots == favourite) > 0.95
    assert again.weights.max() == 1.0 and np.all(again.weights > 0)


def test_starting_a_new_episode_evicts_the_slot_it_reuses() -> None:
    replay = SequenceReplay(
        24, 12, 3, HIDDEN, BURN_IN, SEQUENCE, np.random.default_rng(0)
    )  # 2 slots
    for episode in range(3):
        replay.start_episode(np.array([episode * 100, 0, 0], dtype=np.float32))
        for t in range(5):
            replay.add(
                np.zeros(HIDDEN),
                np.zeros(HIDDEN),
                0,
                0.0,
                np.array([episode * 100 + t + 1, 0, 0], dtype=np.float32),
                False,
            )
    batch = replay.sample(300)
    assert set((batch.observations[:, 0, 0] // 100).astype(int).tolist()) == {1, 2}


def _agent(seed: int = 0) -> RecurrentDDQN:
    hp = validate_hyperparameters(
        "ddqn_lstm",
        {
            "hidden_sizes": [8],
            "lstm_hidden_size": 6,
            "learning_starts": 30,
            "buffer_size": 200,
            "sequence_length": 5,
            "burn_in": 3,
            "batch_size": 4,
            "train_freq": 1,
        },
    )
    return RecurrentDDQN(AgentContext(StandInTriggerEnv(10), hp, seed, 10), prioritized=False)


def test_hidden_state_is_zero_at_every_episode_start_and_carried_otherwise() -> None:
    agent = _agent()
    agent.learn(100, lambda report: True)
    stored = agent.replay.lengths > 0
    assert stored.sum() == 10
    assert np.all(agent.replay.hidden_h[stored, 0] == 0.0) and np.all(
        agent.replay.hidden_c[stored, 0] == 0.0
    )
    assert np.all(np.abs(agent.replay.hidden_h[stored, 1:]).sum(axis=2) > 0)
    assert agent.updates > 0
    policy = LearnedTriggerPolicy(agent)
    policy.act(np.ones(12, dtype=np.float32), {})
    assert float(th.abs(policy._state[0]).sum()) > 0
    policy.reset()
    assert float(th.abs(policy._state[0]).sum()) == 0.0


def test_acting_step_by_step_equals_the_training_unroll() -> None:
    agent = _agent()
    agent.learn(60, lambda report: True)
    env = StandInTriggerEnv(10)
    observation, _ = env.reset(seed=3)
    state = agent.initial_state()
    observations, acting_q = [], []
    for _ in range(10):
        observations.append(observation)
        q, state = agent._q_values(observation, state)
        acting_q.append(q)
        observation, *_ = env.step(int(np.argmax(q)))
    with th.no_grad():
        unrolled, _ = agent.q_net(
            th.as_tensor(np.array(observations)).unsqueeze(0)
        )  # zero state at start
    np.testing.assert_allclose(unrolled[0].numpy(), np.array(acting_q), rtol=1e-5, atol=1e-6)


def test_loss_ignores_steps_outside_the_mask() -> None:
    agent = _agent()
    agent.learn(60, lambda report: True)
    batch = agent.replay.sample(4)
    loss, _ = agent.sequence_loss(batch)
    outside = batch.loss_mask == 0
    changed = batch.__class__(
        **{**batch.__dict__, "rewards": np.where(outside, 1e3, batch.rewards).astype(np.float32)}
    )
    changed_loss, _ = agent.sequence_loss(changed)
    # rewards of unmasked steps are what is trained on; masked ones must not matter
    assert changed_loss.item() == loss.item()
    inside = batch.__class__(
        **{**batch.__dict__, "rewards": np.where(~outside, 1e3, batch.rewards).astype(np.float32)}
    )
    assert agent.sequence_loss(inside)[0].item() > loss.item()


def test_per_variant_updates_sequence_priorities_during_training() -> None:
    hp = validate_hyperparameters(
        "ddqn_lstm_per",
        {
            "hidden_sizes": [8],
            "lstm_hidden_size": 6,
            "learning_starts": 30,
            "buffer_size": 200,
            "sequence_length": 5,
            "burn_in": 3,
            "batch_size": 4,
            "train_freq": 1,
        },
    )
    agent = RecurrentDDQN(AgentContext(StandInTriggerEnv(10), hp, 0, 10), prioritized=True)
    agent.learn(80, lambda report: True)
    assert agent.algorithm == "ddqn_lstm_per" and agent.replay.prioritized
    stored = agent.replay.tree.priorities()[agent.replay.tree.priorities() > 0]
    assert len(np.unique(np.round(stored, 8))) > 2  # |TD|-based priorities, not all equal
    assert agent.replay.beta > agent.replay.beta_start
