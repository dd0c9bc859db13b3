"""A plugin's algorithm metadata (display name, order, family, budget, test hyperparameters):
the defaults of what it omits, what it declares, and the refusals, naming the field."""

from __future__ import annotations

import pytest
from pydantic import Field, ValidationError

from worker.config.plugins import TriggerPolicyPlugin
from worker.hyperparams import (
    ALGORITHM_FAMILIES,
    BUILTIN_ALGORITHMS,
    PLUGIN_DEFAULT_ORDER,
    Hyperparameters,
    PluginOrigin,
)

ORIGIN = PluginOrigin(distribution=None, entry_point="pkg.spec:plugin", implementation="pkg:Cls")


class CountHyperparameters(Hyperparameters):
    every: int = Field(3, ge=1, le=100, description="Trigger every n-th step.")


def _plugin(**fields: object) -> TriggerPolicyPlugin:
    return TriggerPolicyPlugin.model_validate(
        {"description": "Counts.", "hyperparameters": CountHyperparameters, "policy": "pkg:Cls"}
        | fields
    )


def test_omitted_metadata_takes_its_defaults_after_the_builtins() -> None:
    baseline = _plugin().spec("counter", ORIGIN)
    assert (baseline.display_name, baseline.family) == ("counter", "baseline")
    assert baseline.order == PLUGIN_DEFAULT_ORDER
    assert baseline.order > max(spec.order for spec in BUILTIN_ALGORITHMS.values())
    assert baseline.paper_budget_seconds is None and baseline.test_hyperparameters == {}
    assert _plugin(learned=True).spec("counter", ORIGIN).family == "other"


def test_declared_metadata_reaches_the_spec() -> None:
    spec = _plugin(
        learned=True,
        display_name="Counter",
        order=7,
        family="value",
        paper_budget_seconds=42.0,
        test_hyperparameters={"every": 2},
    ).spec("counter", ORIGIN)
    assert (spec.display_name, spec.order, spec.family) == ("Counter", 7, "value")
    assert spec.paper_budget_seconds == 42.0 and spec.test_hyperparameters == {"every": 2}


@pytest.mark.parametrize(
    ("fields", "field"),
    [
        ({"family": "genetic"}, "family"),
        ({"test_hyperparameters": {"every": 0}}, "test_hyperparameters"),
        ({"order": -1}, "order"),
        ({"paper_budget_seconds": 0}, "paper_budget_seconds"),
    ],
)
def test_bad_metadata_is_refused_naming_the_field(fields: dict[str, object], field: str) -> None:
    with pytest.raises(ValidationError) as refused:
        _plugin(**fields)
    assert field in str(refused.value)


def test_every_builtin_declares_known_metadata() -> None:
    assert {spec.family for spec in BUILTIN_ALGORITHMS.values()} <= set(ALGORITHM_FAMILIES)
    assert len({spec.order for spec in BUILTIN_ALGORITHMS.values()}) == len(BUILTIN_ALGORITHMS)
    for spec in BUILTIN_ALGORITHMS.values():
        spec.hyperparameters.model_validate(spec.test_hyperparameters)  # valid test sizes
        assert (spec.paper_budget_seconds is not None) == spec.learned, spec.name
