"""Build the policy of a trigger-policy plugin (``worker.config.plugins``, ``docs/plugins.md``).

Discovery only reads a plugin's metadata; this module imports its implementation when a run
needs it, so a plugin whose policy module is broken fails that run, with the plugin's name and
the import error in the run's error, and nothing else.
"""

from __future__ import annotations

from typing import Any

from worker.config import RunConfig
from worker.config.algorithms import ALGORITHMS, AlgorithmSpec


class PluginPolicyError(RuntimeError):
    """A plugin's implementation cannot be imported or does not honour the contract."""


def plugin_spec(algorithm: str) -> AlgorithmSpec | None:
    """The spec of ``algorithm`` when a plugin provides it, else None (built in)."""
    spec = ALGORITHMS.get(algorithm)
    return spec if spec is not None and spec.plugin is not None else None


def _implementation(spec: AlgorithmSpec) -> Any:
    assert spec.plugin is not None
    try:
        return spec.plugin.load_implementation()
    except Exception as error:
        raise PluginPolicyError(
            f"trigger-policy plugin {spec.name!r}: cannot import its policy "
            f"{spec.plugin.implementation!r} ({type(error).__name__}: {error})"
        ) from error


def build_plugin_baseline(config: RunConfig) -> Any:
    """The ``TriggerPolicy`` of a baseline plugin: ``cls(hyperparameters, config)``."""
    spec = plugin_spec(config.algorithm)
    if spec is None or spec.learned:
        raise ValueError(f"algorithm: {config.algorithm!r} is not a baseline plugin")
    cls = _implementation(spec)
    policy = cls(config.typed_hyperparameters(), config)
    missing = [name for name in ("reset", "act") if not callable(getattr(policy, name, None))]
    if missing:
        raise PluginPolicyError(
            f"trigger-policy plugin {spec.name!r}: {spec.plugin.implementation if spec.plugin else ''} "
            f"has no {' and no '.join(missing)} method (a trigger policy needs reset() and "
            "act(observation, info))"
        )
    return policy


def register_plugin_agent(algorithm: str) -> None:
    """Make a learned plugin's ``Agent`` class known to ``worker.agents.registry``.

    The registry builds, loads and names the checkpoints of learned algorithms by name; a
    plugin's class joins it on first use in this process (built-ins are never replaced).
    """
    spec = plugin_spec(algorithm)
    if spec is None or not spec.learned:
        return
    from worker.agents import registry
    from worker.agents.base import Agent

    if algorithm in registry.AGENTS:
        return
    cls = _implementation(spec)
    if not (isinstance(cls, type) and issubclass(cls, Agent)):
        raise PluginPolicyError(
            f"trigger-policy plugin {algorithm!r}: a learned policy must be a subclass of "
            f"worker.agents.base.Agent; {spec.plugin.implementation if spec.plugin else cls!r} "
            "is not"
        )
    registry.register_agent(algorithm, cls)
