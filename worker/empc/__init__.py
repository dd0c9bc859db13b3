"""The science: vehicle model, plant, compiled NMPC, event-triggered MPC environment, baselines.

Importing this package registers the Gymnasium id ``EventTriggeredMPC-v0`` (cheap: the
environment module, and with it CasADi, is loaded only when the environment is made).
"""

from __future__ import annotations

import gymnasium

ENV_ID = "EventTriggeredMPC-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="worker.empc.env:EventTriggeredMPCEnv")
