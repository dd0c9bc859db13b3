"""The stage cost ``l(x, u)`` of the MPC and of the reward (paper eq. 12, reference weights)."""

from __future__ import annotations

import casadi as ca

from worker.config import MPCConfig, ScenarioConfig
from worker.empc.paths import reference_expression
from worker.empc.vehicle import L_X, L_Y, STEERING, TORQUE


def tracking_error(x: ca.SX, scenario: ScenarioConfig) -> ca.SX:
    """Lateral error ``l_y - l_y_ref(l_x)`` (m) to the scenario's path."""
    return x[L_Y] - reference_expression(scenario.path, x[L_X])


def stage_cost(x: ca.SX, u: ca.SX, scenario: ScenarioConfig, mpc: MPCConfig) -> ca.SX:
    """``Q_t (l_y - ref)^2 + u^T Q_u u`` with u_ref = 0."""
    return (
        mpc.q_tracking * tracking_error(x, scenario) ** 2
        + mpc.q_torque * u[TORQUE] ** 2
        + mpc.q_steering * u[STEERING] ** 2
    )
