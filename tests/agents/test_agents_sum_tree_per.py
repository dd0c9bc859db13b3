"""Sum tree invariants and prioritized replay sampling (proportions, weights, priorities)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chisquare

from tests.agents.standin_env import StandInTriggerEnv
from worker.agents.prioritized_replay import PrioritizedReplayBuffer
from worker.agents.sum_tree import SumTree


def _internal_sums_consistent(tree: SumTree) -> bool:
    nodes = tree._nodes
    inner = np.arange(1, tree._leaf_offset)
    return bool(np.allclose(nodes[inner], nodes[2 * inner] + nodes[2 * inner + 1]))


@settings(max_examples=60, deadline=None)
@given(
    capacity=st.integers(1, 70),
    updates=st.lists(st.tuples(st.integers(0, 69), st.floats(0.0, 100.0)), min_size=1, max_size=40),
)
def test_every_inner_node_is_the_sum_of_its_children(
    capacity: int, updates: list[tuple[int, float]]
) -> None:
    tree = SumTree(capacity)
    expected = np.zeros(capacity)
    for slot, priority in updates:
        slot %= capacity
        tree.update(np.array([slot]), np.array([priority]))
        expected[slot] = priority
    assert _internal_sums_consistent(tree)
    assert tree.total == pytest.approx(expected.sum())
    np.testing.assert_allclose(tree.priorities(), expected)


def test_batched_update_with_duplicates_keeps_last_value() -> None:
    tree = SumTree(10)
    tree.update(np.array([3, 5, 3]), np.array([1.0, 2.0, 4.0]))
    assert tree.priorities(np.array([3, 5])).tolist() == [4.0, 2.0]
    assert tree.total == pytest.approx(6.0)
    assert _internal_sums_consistent(tree)


def test_find_maps_cumulative_values_to_slots() -> None:
    tree = SumTree(5)
    tree.update(np.arange(5), np.array([1.0, 0.0, 2.0, 3.0, 4.0]))
    # cumulative intervals: [0,1) -> 0, [1,3) -> 2, [3,6) -> 3, [6,10) -> 4; slot 1 has zero mass
    found = tree.find(np.array([0.0, 0.99, 1.0, 2.99, 3.0, 5.99, 6.0, 9.999, 10.0]))
    assert found.tolist() == [0, 0, 2, 2, 3, 3, 4, 4, 4]


def test_zero_priority_slots_are_never_sampled() -> None:
    tree = SumTree(9)
    tree.update(np.array([0, 4, 8]), np.array([1.0, 1.0, 1.0]))
    samples = tree.sample(5000, np.random.default_rng(0))
    assert set(samples.tolist()) <= {0, 4, 8}


def test_rejects_negative_and_out_of_range() -> None:
    tree = SumTree(4)
    with pytest.raises(ValueError):
        tree.update(np.array([0]), np.array([-1.0]))
    with pytest.raises(IndexError):
        tree.update(np.array([4]), np.array([1.0]))
    with pytest.raises(ValueError):
        tree.sample(1, np.random.default_rng(0))


def _filled_buffer(priorities: np.ndarray, alpha: float) -> PrioritizedReplayBuffer:
    env = StandInTriggerEnv()
    buffer = PrioritizedReplayBuffer(
        len(priorities),
        env.observation_space,
        env.action_space,
        device="cpu",
        alpha=alpha,
        seed=7,
        priority_eps=1e-5,
        beta_start=0.4,
        beta_steps=100,
    )
    observation = np.zeros((1, 12), dtype=np.float32)
    for index in range(len(priorities)):
        observation[0, 0] = index
        buffer.add(
            observation, observation, np.array([[0]]), np.array([0.0]), np.array([False]), [{}]
        )
    buffer.update_priorities(np.arange(len(priorities)), priorities - buffer.priority_eps)
    return buffer


def test_sampling_proportions_follow_p_to_the_alpha() -> None:
    priorities = np.array([0.1, 0.5, 1.0, 2.0, 4.0, 0.05, 3.0, 1.5])
    alpha = 0.6
    buffer = _filled_buffer(priorities, alpha)
    draws = 40_000
    counts = np.zeros(len(priorities))
    for _ in range(draws // 500):
        batch = buffer.sample(500)
        counts += np.bincount(batch.indices, minlength=len(priorities))
        # the observation column 0 holds the slot index: samples are the sampled transitions
        np.testing.assert_array_equal(batch.observations[:, 0].numpy().astype(int), batch.indices)
    expected = priorities**alpha / (priorities**alpha).sum() * draws
    result = chisquare(counts, expected)
    assert result.pvalue > 1e-3, (counts, expected)
    # ... and not uniform (the test could tell the difference)
    assert chisquare(counts, np.full(len(priorities), draws / len(priorities))).pvalue < 1e-9


def test_importance_weights_are_normalised_and_at_most_one() -> None:
    priorities = np.array([0.1, 0.5, 1.0, 2.0, 4.0, 0.05, 3.0, 1.5])
    buffer = _filled_buffer(priorities, 0.6)
    batch = buffer.sample(64)
    weights = batch.weights.numpy().reshape(-1)
    assert weights.max() == pytest.approx(1.0)
    assert np.all(weights <= 1.0 + 1e-7) and np.all(weights > 0)
    # rarer transitions get larger weights: (N P(i))^-beta, ordered opposite to the priority
    sampled_priority = priorities[batch.indices]
    order = np.argsort(sampled_priority)
    assert np.all(np.diff(weights[order]) <= 1e-6)
    beta = buffer.beta
    probabilities = priorities[batch.indices] ** 0.6 / (priorities**0.6).sum()
    raw = (len(priorities) * probabilities) ** (-beta)
    np.testing.assert_allclose(weights, raw / raw.max(), rtol=1e-5)


def test_new_transitions_get_max_priority_and_beta_anneals() -> None:
    buffer = _filled_buffer(np.array([0.2, 5.0, 1.0]), 0.6)
    assert buffer.beta == pytest.approx(0.4 + 0.6 * 3 / 100)
    observation = np.zeros((1, 12), dtype=np.float32)
    position = buffer.pos
    buffer2 = PrioritizedReplayBuffer(
        4, buffer.observation_space, buffer.action_space, device="cpu", alpha=0.6
    )
    buffer2.add(observation, observation, np.array([[1]]), np.array([0.0]), np.array([False]), [{}])
    assert buffer2.tree.priorities(np.array([0]))[0] == pytest.approx(
        1.0
    )  # initial max priority is 1
    buffer.add(observation, observation, np.array([[1]]), np.array([0.0]), np.array([False]), [{}])
    assert buffer.tree.priorities(np.array([position]))[0] == pytest.approx(5.0**0.6)
    for _ in range(200):
        buffer.add(
            observation, observation, np.array([[1]]), np.array([0.0]), np.array([False]), [{}]
        )
    assert buffer.beta == 1.0


def test_priority_is_abs_td_plus_eps() -> None:
    buffer = _filled_buffer(np.ones(4), 1.0)
    buffer.update_priorities(np.array([0, 1]), np.array([-0.5, 0.25]))
    np.testing.assert_allclose(buffer.tree.priorities(np.array([0, 1])), [0.5 + 1e-5, 0.25 + 1e-5])


def test_time_limit_truncation_is_not_terminal() -> None:
    env = StandInTriggerEnv()
    buffer = PrioritizedReplayBuffer(
        4, env.observation_space, env.action_space, device="cpu", seed=0
    )
    observation = np.zeros((1, 12), dtype=np.float32)
    buffer.add(
        observation,
        observation,
        np.array([[0]]),
        np.array([0.0]),
        np.array([True]),
        [{"TimeLimit.truncated": True}],
    )
    buffer.add(
        observation,
        observation,
        np.array([[0]]),
        np.array([0.0]),
        np.array([True]),
        [{"TimeLimit.truncated": False}],
    )
    batch = buffer.sample(200)
    dones = batch.dones.numpy().reshape(-1)
    assert set(dones[batch.indices == 0].tolist()) == {0.0}
    assert set(dones[batch.indices == 1].tolist()) == {1.0}
