"""``/api/algorithms``: what the browser needs to generate the run form.

Built-in algorithms and installed plugins (``docs/plugins.md``) alike; a plugin that failed to
load is listed under ``unavailable`` with the reason, never in ``items``.
"""

from __future__ import annotations

from functools import lru_cache

from fastapi import APIRouter

from backend.form_schema import form_fields
from backend.schemas import (
    AlgorithmOut,
    AlgorithmsOut,
    FormField,
    ModelForm,
    UnavailableAlgorithmOut,
)
from worker.config import RunConfig
from worker.config.plugins import unavailable_plugins
from worker.hyperparams import ALGORITHMS

router = APIRouter(tags=["algorithms"])

# Fields of RunConfig the form takes from elsewhere (the algorithm list, its hyperparameters),
# and ``reevaluation``, which only POST /api/runs/{id}/evaluations sets.
RUN_CONFIG_FORM_EXCLUDES = frozenset({"algorithm", "hyperparameters", "reevaluation"})


@lru_cache(maxsize=1)
def algorithm_catalogue() -> AlgorithmsOut:
    items = [
        AlgorithmOut(
            name=spec.name,
            display_name=spec.display_name,
            order=spec.order,
            family=spec.family,
            description=spec.description,
            learned=spec.learned,
            default_total_steps=spec.default_total_steps,
            plugin=None if spec.plugin is None else (spec.plugin.distribution or spec.name),
            hyperparameters=ModelForm(
                schema_=spec.hyperparameters.model_json_schema(),
                fields=[FormField(**f) for f in form_fields(spec.hyperparameters)],
            ),
        )
        for spec in ALGORITHMS.values()
    ]
    run_defaults = RunConfig(algorithm=next(iter(ALGORITHMS))).model_dump(mode="json")
    run_config = ModelForm(
        schema_=RunConfig.model_json_schema(),
        fields=[
            FormField(**f)
            for f in form_fields(RunConfig, RUN_CONFIG_FORM_EXCLUDES, defaults=run_defaults)
        ],
    )
    unavailable = [
        UnavailableAlgorithmOut(
            name=broken.name,
            entry_point=broken.entry_point,
            distribution=broken.distribution,
            reason=broken.reason,
        )
        for broken in unavailable_plugins()
    ]
    return AlgorithmsOut(items=items, run_config=run_config, unavailable=unavailable)


@router.get("/api/algorithms", response_model=AlgorithmsOut)
def algorithms() -> AlgorithmsOut:
    return algorithm_catalogue()
