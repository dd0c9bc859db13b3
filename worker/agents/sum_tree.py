"""A sum tree over a fixed number of non-negative priorities, vectorised with numpy.

Leaves hold the priorities; every inner node holds the sum of its two children, so the root is
the total. Updating k leaves and drawing k samples each cost O(k log N) numpy work, done one tree
level at a time for the whole batch (no Python loop over the batch).
"""

from __future__ import annotations

import numpy as np


class SumTree:
    """Priorities of ``capacity`` slots; slot i is sampled with probability p_i / sum(p)."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        # Leaves start at index `_leaf_offset`; padding the leaf count to a power of two keeps every
        # leaf at the same depth, so the descent in `find` is one vectorised step per level.
        self._depth = max(1, int(np.ceil(np.log2(capacity))))
        self._leaf_offset = 1 << self._depth
        self._nodes = np.zeros(2 * self._leaf_offset, dtype=np.float64)

    @property
    def total(self) -> float:
        return float(self._nodes[1])

    def priorities(self, slots: np.ndarray | None = None) -> np.ndarray:
        leaves = self._nodes[self._leaf_offset : self._leaf_offset + self.capacity]
        return leaves.copy() if slots is None else leaves[np.asarray(slots, dtype=np.int64)]

    def max_priority(self) -> float:
        return float(self._nodes[self._leaf_offset : self._leaf_offset + self.capacity].max())

    def min_positive_priority(self) -> float:
        leaves = self._nodes[self._leaf_offset : self._leaf_offset + self.capacity]
        positive = leaves[leaves > 0.0]
        return float(positive.min()) if positive.size else 0.0

    def update(self, slots: np.ndarray, priorities: np.ndarray) -> None:
        """Set the priorities of ``slots`` (duplicates: the last value wins) and fix the sums."""
        slots = np.asarray(slots, dtype=np.int64).reshape(-1)
        priorities = np.asarray(priorities, dtype=np.float64).reshape(-1)
        if slots.shape != priorities.shape:
            raise ValueError("slots and priorities must have the same length")
        if slots.size == 0:
            return
        if slots.min() < 0 or slots.max() >= self.capacity:
            raise IndexError(f"slot outside [0, {self.capacity})")
        if not np.all(np.isfinite(priorities)) or priorities.min() < 0.0:
            raise ValueError("priorities must be finite and >= 0")
        nodes = slots + self._leaf_offset
        self._nodes[nodes] = priorities  # fancy assignment: last duplicate wins
        parents = nodes
        for _ in range(self._depth):
            parents = np.unique(parents // 2)
            self._nodes[parents] = self._nodes[2 * parents] + self._nodes[2 * parents + 1]

    def find(self, values: np.ndarray) -> np.ndarray:
        """Slots whose cumulative-priority interval contains each value in [0, total)."""
        values = np.asarray(values, dtype=np.float64).reshape(-1).copy()
        nodes = np.ones(values.shape, dtype=np.int64)
        for _ in range(self._depth):
            left = 2 * nodes
            left_sum = self._nodes[left]
            go_right = values >= left_sum
            # Never step into an empty subtree (rounding can put a value just past the total).
            go_right &= self._nodes[left + 1] > 0.0
            go_right |= left_sum <= 0.0
            values = np.where(go_right, values - left_sum, values)
            nodes = np.where(go_right, left + 1, left)
        return np.minimum(nodes - self._leaf_offset, self.capacity - 1)

    def sample(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """``count`` slots drawn independently with probability proportional to priority."""
        total = self.total
        if total <= 0.0:
            raise ValueError("cannot sample from a tree whose priorities are all zero")
        return self.find(rng.uniform(0.0, total, size=count))
