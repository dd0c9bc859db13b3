"""Trigger-policy plugins: packages that add algorithms through the entry-point group
``empc.trigger_policies`` (the contract is in ``docs/plugins.md``).

An entry point names a ``TriggerPolicyPlugin``: the metadata the API, the form and ``RunConfig``
validation need (description, hyperparameter model, learned or not), and the policy class as a
dotted path, so discovering a plugin imports only its light spec module. The implementation
(which may import torch) is imported when a run builds the policy, in the worker.

Discovery runs once per process, the first time ``worker.hyperparams.ALGORITHMS`` is read; a
plugin that fails to import or validate is logged and listed by ``unavailable_plugins()`` with
the reason, and every other algorithm keeps working.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from worker.hyperparams import (
    ALGORITHM_FAMILIES,
    PLUGIN_DEFAULT_ORDER,
    AlgorithmSpec,
    Hyperparameters,
    PluginOrigin,
)

ENTRY_POINT_GROUP = "empc.trigger_policies"
# Algorithm names end up in URLs, CSV columns, method labels and db.models.ALGORITHM_MAX_CHARS.
PLUGIN_NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]{0,39}$")
# "package.module:ClassName", the syntax of entry points themselves.
IMPLEMENTATION_PATTERN = re.compile(
    r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*$"
)
DEFAULT_BASELINE_TOTAL_STEPS = 100  # as the built-in baselines: they train nothing
DEFAULT_LEARNED_TOTAL_STEPS = 50_000  # the paper's off-policy budget

logger = logging.getLogger("worker.plugins")


class TriggerPolicyPlugin(BaseModel):
    """What a plugin's entry point names: a trigger policy's metadata and where its class is.

    The algorithm's name is the entry point's name (``[project.entry-points."empc.trigger_policies"]
    my_policy = "my_package.spec:plugin"``).
    """

    model_config = ConfigDict(frozen=True, extra="forbid", arbitrary_types_allowed=True)

    description: str = Field(..., min_length=1, max_length=300, description="One line.")
    hyperparameters: type[Hyperparameters] = Field(
        ..., description="A worker.hyperparams.Hyperparameters subclass; every field a default."
    )
    policy: str = Field(
        ...,
        description="'package.module:ClassName' of the implementation, imported only when a run "
        "builds the policy. Baseline: constructed as cls(hyperparameters, config), with reset() "
        "and act(observation, info) -> 0 or 1. Learned: a worker.agents.base.Agent subclass.",
    )
    learned: bool = Field(False, description="True: the class is an Agent that trains.")
    default_total_steps: int | None = Field(
        None,
        gt=0,
        le=100_000_000,
        description="Budget of a sweep that sets none; default 100 (baseline) or 50,000 (learned).",
    )
    stochastic_policy: bool = Field(
        False,
        description="Learned only: the policy is a distribution (Agent.action_probabilities); "
        "evaluation samples from it under action_selection auto.",
    )

    display_name: str | None = Field(
        None, min_length=1, max_length=40, description="The label people read; default the name."
    )
    order: int = Field(
        PLUGIN_DEFAULT_ORDER,
        ge=0,
        le=1_000_000,
        description="Place in lists and tables, ascending; default after every built-in "
        "algorithm (ties sort by name).",
    )
    family: str | None = Field(
        None,
        description="The kind of method, one of " + ", ".join(ALGORITHM_FAMILIES) + "; default "
        "baseline when not learned, else other.",
    )
    paper_budget_seconds: float | None = Field(
        None,
        gt=0,
        le=1e7,
        description="Measured wall time of one run at default_total_steps, in seconds (the grids' "
        "claim order); default: the longest measured built-in.",
    )
    test_hyperparameters: dict[str, Any] = Field(
        default_factory=dict,
        description="Tiny hyperparameters tests train it with (validated against the model).",
    )

    @field_validator("family")
    @classmethod
    def _known_family(cls, value: str | None) -> str | None:
        if value is not None and value not in ALGORITHM_FAMILIES:
            raise ValueError(f"must be one of {', '.join(ALGORITHM_FAMILIES)}")
        return value

    @model_validator(mode="after")
    def _test_hyperparameters_valid(self) -> TriggerPolicyPlugin:
        try:
            self.hyperparameters.model_validate(self.test_hyperparameters)
        except ValidationError as error:
            raise ValueError(f"test_hyperparameters: {_reason(error)}") from None
        return self

    @field_validator("description")
    @classmethod
    def _one_line(cls, value: str) -> str:
        if "\n" in value.strip():
            raise ValueError("must be one line")
        return value.strip()

    @field_validator("hyperparameters")
    @classmethod
    def _hyperparameter_model(cls, value: Any) -> type[Hyperparameters]:
        if not (isinstance(value, type) and issubclass(value, Hyperparameters)):
            raise ValueError("must be a subclass of worker.hyperparams.Hyperparameters")
        without_default = [name for name, info in value.model_fields.items() if info.is_required()]
        if without_default:
            raise ValueError(f"every field needs a default; {', '.join(without_default)} has none")
        try:
            value()
        except ValidationError as error:
            raise ValueError(f"its defaults are invalid ({_reason(error)})") from None
        try:
            value.model_json_schema()
        except Exception as error:
            raise ValueError(f"has no JSON schema ({error})") from None
        return value

    @field_validator("policy")
    @classmethod
    def _dotted_path(cls, value: str) -> str:
        if not IMPLEMENTATION_PATTERN.match(value):
            raise ValueError(f"{value!r} is not 'package.module:ClassName'")
        return value

    def spec(self, name: str, origin: PluginOrigin) -> AlgorithmSpec:
        """The registry entry of this plugin under the algorithm name ``name``."""
        default_steps = self.default_total_steps or (
            DEFAULT_LEARNED_TOTAL_STEPS if self.learned else DEFAULT_BASELINE_TOTAL_STEPS
        )
        return AlgorithmSpec(
            name=name,
            description=self.description,
            learned=self.learned,
            hyperparameters=self.hyperparameters,
            default_total_steps=default_steps,
            stochastic_policy=self.learned and self.stochastic_policy,
            plugin=origin,
            display_name=self.display_name or name,
            order=self.order,
            family=self.family or ("other" if self.learned else "baseline"),
            paper_budget_seconds=self.paper_budget_seconds if self.learned else None,
            test_hyperparameters=self.test_hyperparameters,
        )


@dataclass(frozen=True)
class UnavailablePlugin:
    """A plugin that is installed but cannot be used, and why."""

    name: str
    entry_point: str
    distribution: str | None
    reason: str


@dataclass(frozen=True)
class PluginDiscovery:
    available: dict[str, AlgorithmSpec]
    unavailable: tuple[UnavailablePlugin, ...]


def _distribution_name(entry_point: EntryPoint) -> str | None:
    dist = getattr(entry_point, "dist", None)
    return None if dist is None else str(dist.metadata["Name"])


def _load_one(entry_point: EntryPoint, taken: set[str]) -> AlgorithmSpec:
    """The spec of one entry point; raises ``ValueError`` (or what its import raises)."""
    name = entry_point.name
    if not PLUGIN_NAME_PATTERN.match(name):
        raise ValueError(
            f"the entry point name {name!r} is not an algorithm name (lower case letters, digits "
            "and _, starting with a letter, at most 40 characters)"
        )
    if name in taken:
        raise ValueError(f"the algorithm name {name!r} is taken (built in or another plugin)")
    loaded = entry_point.load()
    if not isinstance(loaded, TriggerPolicyPlugin):
        raise ValueError(
            f"{entry_point.value} is a {type(loaded).__name__}, not a "
            "worker.config.plugins.TriggerPolicyPlugin"
        )
    origin = PluginOrigin(
        distribution=_distribution_name(entry_point),
        entry_point=entry_point.value,
        implementation=loaded.policy,
    )
    return loaded.spec(name, origin)


def _reason(error: BaseException) -> str:
    """One line saying what is wrong; a validation error names its fields."""
    if isinstance(error, ValidationError):
        problems = "; ".join(
            f"{'.'.join(str(part) for part in item['loc']) or error.title}: "
            + str(item["msg"]).removeprefix("Value error, ")
            for item in error.errors()
        )
        return f"{error.title} is invalid: {problems}"
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0] if text else ''}".rstrip(": ")


def discover_plugins(builtin_names: set[str]) -> PluginDiscovery:
    """Load every installed plugin of ``ENTRY_POINT_GROUP`` (never raises for a plugin's fault)."""
    available: dict[str, AlgorithmSpec] = {}
    unavailable: list[UnavailablePlugin] = []
    found = sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name)
    for entry_point in found:
        try:
            spec = _load_one(entry_point, builtin_names | set(available))
        except Exception as error:  # a broken plugin must never take the others down
            reason = _reason(error)
            logger.warning(
                "trigger-policy plugin %r (%s) is unavailable: %s",
                entry_point.name,
                entry_point.value,
                reason,
            )
            unavailable.append(
                UnavailablePlugin(
                    name=entry_point.name,
                    entry_point=entry_point.value,
                    distribution=_distribution_name(entry_point),
                    reason=reason,
                )
            )
            continue
        available[entry_point.name] = spec
        logger.info("trigger-policy plugin %r loaded from %s", entry_point.name, entry_point.value)
    return PluginDiscovery(available=available, unavailable=tuple(unavailable))


def unavailable_plugins() -> tuple[UnavailablePlugin, ...]:
    """The installed plugins that failed to import or validate (discovers them if needed)."""
    from worker.hyperparams import ALGORITHMS

    return ALGORITHMS.unavailable_plugins()
