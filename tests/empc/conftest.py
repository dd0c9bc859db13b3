"""Shared fixtures: one compiled NMPC and one environment for the whole session (compiling is the
slow part; the compiled library is cached on disk between runs)."""

from __future__ import annotations

import numpy as np
import pytest

from worker.config import PAPER_INITIAL_STATE, RunConfig
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.nmpc import NMPC


@pytest.fixture(scope="session")
def default_config() -> RunConfig:
    return RunConfig(algorithm="always")


@pytest.fixture(scope="session")
def nmpc(default_config: RunConfig) -> NMPC:
    return NMPC(default_config.scenario, default_config.mpc)


@pytest.fixture(scope="session")
def reproducible_env() -> EventTriggeredMPCEnv:
    """An environment whose info dicts carry no wall times (fully reproducible)."""
    return EventTriggeredMPCEnv(RunConfig(algorithm="always", rho_c=0.01), record_solve_time=False)


@pytest.fixture()
def paper_x0() -> np.ndarray:
    return np.array(PAPER_INITIAL_STATE, dtype=float)
