"""A plugin whose hyperparameter model has a field without a default: refused at import."""

from __future__ import annotations

from worker.config.algorithms import Hyperparameters
from worker.config.plugins import TriggerPolicyPlugin


class NoDefaultHyperparameters(Hyperparameters):
    gain: float  # no default: the form and RunConfig's {} could not be built


plugin = TriggerPolicyPlugin(
    description="A test plugin with a hyperparameter lacking a default.",
    hyperparameters=NoDefaultHyperparameters,
    policy="empc_test_plugins.count_learner:CountLearner",
)
