"""The stage cost ``l(x, u)`` of the MPC and of the reward (paper eq. 12, reference weights)."""

from __future__ import annotations

import casadi as ca

from worker.config import MPCConfig, ScenarioConfig
from worker.empc.vehicle import L_X, L_Y, STEERING, TORQUE, reference_lateral_position


def tracking_error(x: ca.SX, scenario: ScenarioConfig) -> ca.SX:
    """Lateral error ``l_y - l_y_ref(l_x)`` (m)."""
    return x[L_Y] - reference_lateral_position(
        x[L_X], scenario.path_amplitude_m, scenario.path_period_m
    )


def stage_cost(x: ca.SX, u: ca.SX, scenario: ScenarioConfig, mpc: MPCConfig) -> ca.SX:
    """``Q_t (l_y - ref)^2 + u^T Q_u u`` with u_ref = 0."""
    return (
        mpc.q_tracking * tracking_error(x, scenario) ** 2
        + mpc.q_torque * u[TORQUE] ** 2
        + mpc.q_steering * u[STEERING] ** 2
    )
