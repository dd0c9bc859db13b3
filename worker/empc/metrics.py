"""Evaluation metrics of one episode (paper eqs. 14-15)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def trigger_frequency(actions: Sequence[int] | np.ndarray, steps_per_episode: int) -> float:
    """``A_f = sum_t a_t / T_e``: the fraction of steps at which the MPC was triggered."""
    if steps_per_episode <= 0:
        raise ValueError("steps_per_episode: must be > 0")
    values = np.asarray(actions, dtype=float)
    if values.size > steps_per_episode:
        raise ValueError("actions: more entries than steps_per_episode")
    return float(values.sum() / steps_per_episode)


def mpc_cost(stage_costs: Sequence[float] | np.ndarray, dt: float) -> float:
    """``E_mpc = sum_t l(x_hat_t, u_t) dt``: the closed-loop control cost of the episode."""
    if not dt > 0:
        raise ValueError("dt: must be > 0")
    return float(np.asarray(stage_costs, dtype=float).sum() * dt)
