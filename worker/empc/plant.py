"""The simulated plant: the mismatched vehicle integrated accurately over one sampling interval.

The reference code integrates with an adaptive ODE solver; here a fixed fine-step RK4 (the input
is held constant over the interval) is used instead: it is a single compiled CasADi call per step,
which keeps the environment fast, and agrees with a high-accuracy adaptive integration to better
than 1e-6 (``tests/empc/test_vehicle_plant.py``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from worker.empc.codegen import compile_functions
from worker.empc.vehicle import (
    INPUT_SIZE,
    PLANT_PARAMETERS,
    STATE_SIZE,
    VehicleParameters,
    rk4_step,
    vehicle_rhs_function,
)

PLANT_RK4_SUBSTEPS = 32  # 6.25 ms sub-steps over dt = 0.2 s: error below 1e-6 down to v_x = 3 m/s


def plant_step_expression(
    x: ca.SX,
    u: ca.SX,
    dt_s: float,
    params: VehicleParameters = PLANT_PARAMETERS,
    substeps: int = PLANT_RK4_SUBSTEPS,
) -> ca.SX:
    """Symbolic plant state after ``dt_s`` with input ``u`` held."""
    return rk4_step(vehicle_rhs_function(params, "plant_rhs"), x, u, dt_s, substeps)


def plant_step_function(
    dt_s: float,
    params: VehicleParameters = PLANT_PARAMETERS,
    substeps: int = PLANT_RK4_SUBSTEPS,
) -> ca.Function:
    x = ca.SX.sym("x", STATE_SIZE)
    u = ca.SX.sym("u", INPUT_SIZE)
    x_next = plant_step_expression(x, u, dt_s, params, substeps)
    return ca.Function("empc_plant_step", [x, u], [x_next], ["x", "u"], ["x_next"])


class Plant:
    """Integrates the plant over one sampling interval: ``Plant(dt).step(x, u) -> x_next``."""

    def __init__(
        self,
        dt_s: float,
        params: VehicleParameters = PLANT_PARAMETERS,
        substeps: int = PLANT_RK4_SUBSTEPS,
        *,
        compile: bool = True,
    ) -> None:
        self.dt_s = dt_s
        function = plant_step_function(dt_s, params, substeps)
        self._step = compile_functions([function], "empc_plant", enabled=compile)[function.name()]

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(self._step(x, u)).reshape(STATE_SIZE)
