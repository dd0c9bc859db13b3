"""Plugin specs of the tests: valid ones and the broken ones discovery must report."""

from __future__ import annotations

from pydantic import Field

from worker.config.algorithms import Hyperparameters
from worker.config.plugins import TriggerPolicyPlugin


class CountLearnerHyperparameters(Hyperparameters):
    period_steps: int = Field(2, ge=1, le=100, description="Solve every this many steps.")


# Learned: an Agent subclass that "learns" by running the env and acts periodically.
count_learner = TriggerPolicyPlugin(
    description="A test learner: trains by stepping the env, then solves every k-th step.",
    hyperparameters=CountLearnerHyperparameters,
    policy="empc_test_plugins.count_learner:CountLearner",
    learned=True,
    default_total_steps=40,
)

# Valid metadata whose implementation does not exist: listed, but a run of it fails.
missing_policy = TriggerPolicyPlugin(
    description="A test plugin whose policy module is missing.",
    hyperparameters=CountLearnerHyperparameters,
    policy="empc_test_plugins.no_such_module:Policy",
)

# Not a TriggerPolicyPlugin: discovery refuses it.
not_a_spec = {"description": "a dict is not a plugin", "policy": "x:y"}
