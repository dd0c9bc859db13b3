"""Nonlinear single-track vehicle model (paper eqs. 1-4), one symbolic definition for MPC and plant.

State ``x = [l_x, v_x, l_y, v_y, psi, r]`` (m, m/s, m, m/s, rad, rad/s): position of the centre of
gravity in the global frame, velocities and yaw rate in the vehicle frame, yaw angle.
Input ``u = [T_f, beta_f]``: front axle torque (N*m) and front steering angle (rad). Rear torque,
rear steering and road grade are zero in this task.

The MPC predicts with ``MPC_MODEL_PARAMETERS``; the simulated plant uses ``PLANT_PARAMETERS``, a
deliberately mismatched set (values from ``docs/paper.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import casadi as ca

STATE_NAMES: tuple[str, ...] = ("l_x", "v_x", "l_y", "v_y", "psi", "r")
INPUT_NAMES: tuple[str, ...] = ("T_f", "beta_f")
STATE_SIZE = len(STATE_NAMES)
INPUT_SIZE = len(INPUT_NAMES)

# Index of each state in x (the stage cost and the environment read positions by name).
L_X, V_X, L_Y, V_Y, PSI, YAW_RATE = range(STATE_SIZE)
TORQUE, STEERING = range(INPUT_SIZE)


@dataclass(frozen=True)
class VehicleParameters:
    """Physical parameters of the single-track model."""

    air_density: float = 1.225  # rho_aero, kg/m^3
    mass: float = 1500.0  # m, kg
    drag_coefficient: float = 0.389  # Cd, dimensionless
    tyre_radius: float = 0.2159  # effective tyre radius R, m
    frontal_area: float = 4.0  # A, m^2
    cg_to_front_axle: float = 1.2  # L_xf, m
    cg_to_rear_axle: float = 1.4  # L_xr, m
    road_friction: float = 1.0  # mu, dimensionless
    yaw_inertia: float = 4192.0  # I, kg*m^2
    cornering_coefficient: float = (
        -0.08 * 180.0 / math.pi
    )  # C_alpha, 1/rad (negative by convention)
    gravity: float = 9.8  # g, m/s^2

    def as_tuple(self) -> tuple[float, ...]:
        """All values in field order (used to key compiled code by the problem definition)."""
        return tuple(getattr(self, name) for name in self.__dataclass_fields__)


MPC_MODEL_PARAMETERS = VehicleParameters()


def paper_mismatch(model: VehicleParameters) -> VehicleParameters:
    """The paper's plant: the model 10% lighter, its CG 0.1 m further forward, 5% less road
    friction, 10% more yaw inertia and cornering stiffness, so that open-loop plans drift."""
    return replace(
        model,
        mass=0.9 * model.mass,
        cg_to_front_axle=model.cg_to_front_axle + 0.1,
        cg_to_rear_axle=model.cg_to_rear_axle - 0.1,
        road_friction=0.95 * model.road_friction,
        yaw_inertia=1.1 * model.yaw_inertia,
        cornering_coefficient=1.1 * model.cornering_coefficient,
    )


# The plant differs from the MPC's model so that open-loop plans drift (model mismatch).
PLANT_PARAMETERS = paper_mismatch(MPC_MODEL_PARAMETERS)

# ``scenario.vehicle``: the vehicle the MPC predicts with. "light" and "heavy" are a small car
# and a large SUV of plausible proportions (mass, axle distances, yaw inertia, frontal area);
# tyre and aerodynamic coefficients stay the paper's.
VEHICLE_PRESETS: dict[str, VehicleParameters] = {
    "paper": MPC_MODEL_PARAMETERS,
    "light": replace(
        MPC_MODEL_PARAMETERS,
        mass=1100.0,  # kg
        cg_to_front_axle=1.0,  # m
        cg_to_rear_axle=1.3,  # m
        yaw_inertia=2300.0,  # kg*m^2
        frontal_area=2.9,  # m^2
    ),
    "heavy": replace(
        MPC_MODEL_PARAMETERS,
        mass=2200.0,  # kg
        cg_to_front_axle=1.4,  # m
        cg_to_rear_axle=1.6,  # m
        yaw_inertia=6000.0,  # kg*m^2
        frontal_area=4.5,  # m^2
    ),
}

LOW_FRICTION_FACTOR = 0.6  # wet asphalt against dry: mu about 0.6 of the model's


def _low_friction(model: VehicleParameters) -> VehicleParameters:
    mismatched = paper_mismatch(model)
    return replace(mismatched, road_friction=LOW_FRICTION_FACTOR * model.road_friction)


# ``scenario.plant_mismatch``: the simulated plant as a function of the MPC's vehicle.
PLANT_MISMATCH_PRESETS = {
    "paper": paper_mismatch,
    "none": lambda model: model,
    "low_friction": _low_friction,
}


def model_parameters(vehicle: str) -> VehicleParameters:
    """The MPC's vehicle of the preset named ``vehicle`` (``scenario.vehicle``)."""
    return VEHICLE_PRESETS[vehicle]


def plant_parameters(vehicle: str, mismatch: str) -> VehicleParameters:
    """The simulated plant: ``scenario.plant_mismatch`` applied to ``scenario.vehicle``."""
    return PLANT_MISMATCH_PRESETS[mismatch](VEHICLE_PRESETS[vehicle])


def _rotate(angle: ca.SX | float, a: ca.SX | float, b: ca.SX | float) -> tuple[ca.SX, ca.SX]:
    """Rotate the planar vector (a, b) by ``angle`` (counter-clockwise)."""
    c, s = ca.cos(angle), ca.sin(angle)
    return c * a - s * b, s * a + c * b


def vehicle_rhs(x: ca.SX, u: ca.SX, params: VehicleParameters) -> ca.SX:
    """Symbolic ``dx/dt = f(x, u)`` of the single-track model (6x1 SX)."""
    v_x, v_y, psi, r = x[V_X], x[V_Y], x[PSI], x[YAW_RATE]
    torque_front, steer_front = u[TORQUE], u[STEERING]
    torque_rear, steer_rear = 0.0, 0.0
    p = params
    wheelbase = p.cg_to_front_axle + p.cg_to_rear_axle

    # Corner velocities in the vehicle frame, then in each wheel's frame (rotate by -beta).
    front_long, front_lat = _rotate(-steer_front, v_x, v_y + p.cg_to_front_axle * r)
    rear_long, rear_lat = _rotate(-steer_rear, v_x, v_y - p.cg_to_rear_axle * r)
    slip_front = ca.atan(front_lat / front_long)
    slip_rear = ca.atan(rear_lat / rear_long)

    # Static normal load per wheel (the physically right split, as the reference code).
    load_front = p.cg_to_rear_axle * p.mass * p.gravity / (2.0 * wheelbase)
    load_rear = p.cg_to_front_axle * p.mass * p.gravity / (2.0 * wheelbase)

    # Wheel-frame forces (eq. 3), rotated back into the vehicle frame by beta (eq. 2).
    force_x_front, force_y_front = _rotate(
        steer_front,
        torque_front / (2.0 * p.tyre_radius),
        p.cornering_coefficient * p.road_friction * load_front * slip_front,
    )
    force_x_rear, force_y_rear = _rotate(
        steer_rear,
        torque_rear / (2.0 * p.tyre_radius),
        p.cornering_coefficient * p.road_friction * load_rear * slip_rear,
    )
    drag = 0.5 * p.air_density * p.drag_coefficient * p.frontal_area * v_x**2

    return ca.vertcat(
        v_x * ca.cos(psi) - v_y * ca.sin(psi),
        v_y * r + 2.0 * (force_x_front + force_x_rear) / p.mass - drag / p.mass,
        v_x * ca.sin(psi) + v_y * ca.cos(psi),
        -v_x * r + 2.0 * (force_y_front + force_y_rear) / p.mass,
        r,
        (2.0 * p.cg_to_front_axle * force_y_front - 2.0 * p.cg_to_rear_axle * force_y_rear)
        / p.yaw_inertia,
    )


def vehicle_rhs_function(params: VehicleParameters, name: str = "vehicle_rhs") -> ca.Function:
    """``f(x, u) -> dx/dt`` as a CasADi Function (SX)."""
    x = ca.SX.sym("x", STATE_SIZE)
    u = ca.SX.sym("u", INPUT_SIZE)
    return ca.Function(name, [x, u], [vehicle_rhs(x, u, params)], ["x", "u"], ["xdot"])


def rk4_step(rhs: ca.Function, x: ca.SX, u: ca.SX, duration_s: float, substeps: int) -> ca.SX:
    """Integrate ``rhs`` over ``duration_s`` in ``substeps`` classical RK4 steps (u held)."""
    h = duration_s / substeps
    for _ in range(substeps):
        k1 = rhs(x, u)
        k2 = rhs(x + 0.5 * h * k1, u)
        k3 = rhs(x + 0.5 * h * k2, u)
        k4 = rhs(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
