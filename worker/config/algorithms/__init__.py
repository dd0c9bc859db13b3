"""The algorithm registry: every trigger-policy algorithm's spec and hyperparameter model, by name.

Light on purpose (pydantic only): the REST API imports this to validate submitted runs and to
generate the browser's form (``/api/algorithms``), and must not pull torch or casadi.

Each built-in algorithm is declared once, in its own module beside its hyperparameter model
(``baselines``, ``lookahead``, ``lstdq``, ``ddqn``, ``ppo``, ``sac``, ``imitation``: a tuple ``SPECS`` of ``AlgorithmSpec``,
with its display name, order, family, measured budget and test hyperparameters); the registry
line below lists the modules. Defaults follow the paper (Section V-A) and ``docs/paper.md``.
Every field has bounds and a description so the form can be generated from the JSON schema.

``ALGORITHMS`` holds the built-in algorithms and, once it is first read, the installed
trigger-policy plugins (``worker.config.plugins``, ``docs/plugins.md``); ``ALGORITHM_NAMES``,
``BASELINE_ALGORITHMS`` and ``STOCHASTIC_POLICY_ALGORITHMS`` are computed from it on first use.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any

from worker.config.algorithm_spec import (
    ALGORITHM_FAMILIES,
    PAPER_OFF_POLICY_STEPS,
    PAPER_ON_POLICY_STEPS,
    PLUGIN_DEFAULT_ORDER,
    AlgorithmSpec,
    Hyperparameters,
    Location,
    NetworkHyperparameters,
    PluginOrigin,
    located_error,
)
from worker.config.algorithms import baselines, ddqn, imitation, lookahead, lstdq, ppo, sac
from worker.config.algorithms.baselines import (
    THRESHOLD_VARIANTS,
    AlwaysHyperparameters,
    PeriodicHyperparameters,
    RandomHyperparameters,
    ThresholdHyperparameters,
)
from worker.config.algorithms.ddqn import (
    DDQNHyperparameters,
    PERHyperparameters,
    RecurrentPERHyperparameters,
    RecurrentQHyperparameters,
)
from worker.config.algorithms.imitation import ImitationHyperparameters, TeacherHyperparameters
from worker.config.algorithms.lookahead import LookaheadHyperparameters
from worker.config.algorithms.lstdq import LSTDQHyperparameters
from worker.config.algorithms.ppo import PPOHyperparameters, RecurrentPPOHyperparameters
from worker.config.algorithms.sac import SACHyperparameters
from worker.config.plugins import UnavailablePlugin, discover_plugins

__all__ = [
    "ALGORITHMS",
    "ALGORITHM_FAMILIES",
    "ALGORITHM_NAMES",
    "BASELINE_ALGORITHMS",
    "BUILTIN_ALGORITHMS",
    "BUILTIN_ALGORITHM_NAMES",
    "PAPER_OFF_POLICY_STEPS",
    "PAPER_ON_POLICY_STEPS",
    "PLUGIN_DEFAULT_ORDER",
    "STOCHASTIC_POLICY_ALGORITHMS",
    "THRESHOLD_VARIANTS",
    "AlgorithmRegistry",
    "AlgorithmSpec",
    "AlwaysHyperparameters",
    "DDQNHyperparameters",
    "Hyperparameters",
    "ImitationHyperparameters",
    "LSTDQHyperparameters",
    "Location",
    "LookaheadHyperparameters",
    "NetworkHyperparameters",
    "PERHyperparameters",
    "PPOHyperparameters",
    "PeriodicHyperparameters",
    "PluginOrigin",
    "RandomHyperparameters",
    "RecurrentPERHyperparameters",
    "RecurrentPPOHyperparameters",
    "RecurrentQHyperparameters",
    "SACHyperparameters",
    "TeacherHyperparameters",
    "ThresholdHyperparameters",
    "algorithm_names",
    "baseline_algorithms",
    "located_error",
    "stochastic_policy_algorithms",
    "unavailable_plugins",
    "validate_hyperparameters",
]

# The registry line: every built-in algorithm's module, in the order the API lists them.
BUILTIN_MODULES = (baselines, lookahead, lstdq, ddqn, ppo, sac, imitation)
BUILTIN_ALGORITHMS: dict[str, AlgorithmSpec] = {
    spec.name: spec for module in BUILTIN_MODULES for spec in module.SPECS
}

BUILTIN_ALGORITHM_NAMES: tuple[str, ...] = tuple(BUILTIN_ALGORITHMS)


class AlgorithmRegistry(Mapping[str, AlgorithmSpec]):
    """The built-in algorithms, then the installed plugins, by name.

    Plugins are discovered on the first read, once per process: importing this module stays
    cheap, and a plugin's spec module may import ``worker.config`` without a cycle. While
    discovery runs (a plugin module reading the registry at import) only built-ins are seen.
    """

    def __init__(self, builtin: dict[str, AlgorithmSpec]) -> None:
        self._builtin = builtin
        self._merged: dict[str, AlgorithmSpec] | None = None
        self._unavailable: tuple[UnavailablePlugin, ...] = ()
        self._lock = threading.RLock()
        self._discovering = False

    def _all(self) -> dict[str, AlgorithmSpec]:
        merged = self._merged
        if merged is not None:
            return merged
        with self._lock:
            if self._merged is not None:
                return self._merged
            if self._discovering:
                return self._builtin
            self._discovering = True
            try:
                found = discover_plugins(set(self._builtin))
            finally:
                self._discovering = False
            self._unavailable = found.unavailable
            self._merged = {**self._builtin, **found.available}
            return self._merged

    def __getitem__(self, name: str) -> AlgorithmSpec:
        return self._all()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())

    def __contains__(self, name: object) -> bool:
        return name in self._all()

    def unavailable_plugins(self) -> tuple[UnavailablePlugin, ...]:
        """Every installed plugin that failed to import or validate, and why."""
        self._all()
        return self._unavailable

    def rediscover(self) -> None:
        """Forget what was discovered: the next read looks for plugins again (tests)."""
        with self._lock:
            self._merged = None
            self._unavailable = ()


ALGORITHMS = AlgorithmRegistry(BUILTIN_ALGORITHMS)

if TYPE_CHECKING:  # computed from ALGORITHMS on first use (module __getattr__ below)
    ALGORITHM_NAMES: tuple[str, ...]
    BASELINE_ALGORITHMS: tuple[str, ...]
    STOCHASTIC_POLICY_ALGORITHMS: tuple[str, ...]


def algorithm_names() -> tuple[str, ...]:
    return tuple(ALGORITHMS)


def baseline_algorithms() -> tuple[str, ...]:
    return tuple(n for n, s in ALGORITHMS.items() if not s.learned)


def stochastic_policy_algorithms() -> tuple[str, ...]:
    return tuple(n for n, s in ALGORITHMS.items() if s.stochastic_policy)


_DERIVED_NAMES = {
    "ALGORITHM_NAMES": algorithm_names,
    "BASELINE_ALGORITHMS": baseline_algorithms,
    "STOCHASTIC_POLICY_ALGORITHMS": stochastic_policy_algorithms,
}


def __getattr__(name: str) -> Any:
    # Module attributes computed on first access, so that importing this module never
    # discovers plugins; ``from worker.config.algorithms import ALGORITHM_NAMES`` discovers them.
    if name in _DERIVED_NAMES:
        return _DERIVED_NAMES[name]()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def validate_hyperparameters(algorithm: str, values: dict[str, Any]) -> Hyperparameters:
    """Validate ``values`` against ``algorithm``'s model (raises pydantic ValidationError)."""
    return ALGORITHMS[algorithm].hyperparameters.model_validate(values)


def unavailable_plugins() -> tuple[UnavailablePlugin, ...]:
    """The installed plugins that failed to import or validate (discovers them if needed)."""
    return ALGORITHMS.unavailable_plugins()
