"""The vehicle right-hand side against hand-computed values; the plant against a reference ODE."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from worker.empc.plant import Plant
from worker.empc.vehicle import (
    MPC_MODEL_PARAMETERS,
    PLANT_PARAMETERS,
    VehicleParameters,
    vehicle_rhs_function,
)


def _rhs(params: VehicleParameters, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    return np.asarray(vehicle_rhs_function(params)(x, u)).reshape(-1)


def test_straight_driving_with_torque_matches_hand_computation() -> None:
    # v_x = 10 m/s straight ahead, no steering: no slip, so only torque and drag act.
    x = np.array([0.0, 10.0, 0.0, 0.0, 0.0, 0.0])
    u = np.array([50.0, 0.0])
    traction_n = 2 * 50.0 / (2 * 0.2159)  # two front wheels, T / (2 R) each = 231.589 N
    drag_n = 0.5 * 1.225 * 0.389 * 4.0 * 10.0**2  # = 95.305 N
    expected = np.array([10.0, (traction_n - drag_n) / 1500.0, 0.0, 0.0, 0.0, 0.0])
    assert _rhs(MPC_MODEL_PARAMETERS, x, u) == pytest.approx(expected, abs=1e-12)
    assert expected[1] == pytest.approx(0.0908558, abs=1e-6)


def test_cornering_state_matches_hand_computation() -> None:
    # Steering 0.1 rad while yawing, heading psi = 0.3 rad; every force written out by hand.
    l_x, v_x, l_y, v_y, psi, r = 5.0, 10.0, 1.0, 0.2, 0.3, 0.1
    torque, steer = 20.0, 0.1
    m, lf, lr, inertia, radius = 1500.0, 1.2, 1.4, 4192.0, 0.2159
    c_alpha = -0.08 * 180 / math.pi
    load_front = lr * m * 9.8 / (2 * (lf + lr))
    load_rear = lf * m * 9.8 / (2 * (lf + lr))
    # front wheel frame velocities (corner velocity rotated by -steer)
    front_lon = v_x * math.cos(steer) + (v_y + lf * r) * math.sin(steer)
    front_lat = -v_x * math.sin(steer) + (v_y + lf * r) * math.cos(steer)
    slip_front = math.atan(front_lat / front_lon)
    slip_rear = math.atan((v_y - lr * r) / v_x)
    fx_bar, fy_bar = torque / (2 * radius), c_alpha * 1.0 * load_front * slip_front
    fx_front = fx_bar * math.cos(steer) - fy_bar * math.sin(steer)
    fy_front = fx_bar * math.sin(steer) + fy_bar * math.cos(steer)
    fy_rear = c_alpha * 1.0 * load_rear * slip_rear
    drag = 0.5 * 1.225 * 0.389 * 4.0 * v_x**2
    expected = np.array(
        [
            v_x * math.cos(psi) - v_y * math.sin(psi),
            v_y * r + 2 * fx_front / m - drag / m,
            v_x * math.sin(psi) + v_y * math.cos(psi),
            -v_x * r + 2 * (fy_front + fy_rear) / m,
            r,
            (2 * lf * fy_front - 2 * lr * fy_rear) / inertia,
        ]
    )
    x = np.array([l_x, v_x, l_y, v_y, psi, r])
    got = _rhs(MPC_MODEL_PARAMETERS, x, np.array([torque, steer]))
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-12)
    # Sanity of the hand computation itself: steering left turns the car left (r_dot > 0).
    assert expected[5] > 0


def test_plant_parameters_are_the_mismatched_set() -> None:
    p, q = PLANT_PARAMETERS, MPC_MODEL_PARAMETERS
    assert p.mass == pytest.approx(0.9 * q.mass)
    assert (p.cg_to_front_axle, p.cg_to_rear_axle) == pytest.approx((1.3, 1.3))
    assert p.road_friction == pytest.approx(0.95)
    assert p.yaw_inertia == pytest.approx(1.1 * 4192.0)
    assert p.cornering_coefficient == pytest.approx(1.1 * q.cornering_coefficient)
    assert (p.air_density, p.drag_coefficient, p.tyre_radius) == (
        q.air_density,
        q.drag_coefficient,
        q.tyre_radius,
    )


@pytest.mark.parametrize(
    ("x0", "u"),
    [
        ([0.0, 10.0, 0.0, -0.0691, 0.2343, -0.0123], [50.0, 0.54105]),
        ([12.0, 9.0, 2.0, 0.5, -0.4, 0.3], [-50.0, -0.54105]),
        ([3.0, 11.0, -1.0, 0.0, 0.1, 0.0], [0.0, 0.0]),
    ],
)
def test_plant_step_agrees_with_high_accuracy_integration(x0: list[float], u: list[float]) -> None:
    rhs = vehicle_rhs_function(PLANT_PARAMETERS)
    u_array = np.array(u)
    reference = solve_ivp(
        lambda _t, x: np.asarray(rhs(x, u_array)).reshape(-1),
        (0.0, 0.2),
        np.array(x0),
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
    ).y[:, -1]
    plant = Plant(0.2)
    assert np.max(np.abs(plant.step(np.array(x0), u_array) - reference)) < 1e-6


def test_plant_is_accurate_across_the_operating_range() -> None:
    """Random states down to v_x = 3 m/s (where the lateral dynamics are fastest) and inputs."""
    rng = np.random.default_rng(0)
    rhs = vehicle_rhs_function(PLANT_PARAMETERS)
    plant = Plant(0.2)
    for _ in range(40):
        x0 = rng.uniform([0.0, 3.0, -8.0, -2.0, -1.0, -1.0], [100.0, 15.0, 8.0, 2.0, 1.0, 1.0])
        u = rng.uniform([-50.0, -0.54105], [50.0, 0.54105])
        reference = solve_ivp(
            lambda _t, x, u=u: np.asarray(rhs(x, u)).reshape(-1),
            (0.0, 0.2),
            x0,
            method="DOP853",
            rtol=1e-13,
            atol=1e-13,
        ).y[:, -1]
        assert np.max(np.abs(plant.step(x0, u) - reference)) < 1e-6
