"""Request bodies turned into validated ``RunConfig`` objects, with errors that name the field.

Stateless mistakes were refused by the request models already (422, ``backend.run_models``);
what is left here are values that do not fit the stored run they apply to (409 with the same
field errors) and a sweep's grid rules.
"""

from __future__ import annotations

import copy
from typing import Any

from pydantic import BaseModel, ValidationError

from backend.errors import (
    InvalidRequest,
    Location,
    OverLimit,
    StateConflict,
    error_item,
    validation_error_items,
)
from backend.run_models import given, validate_run_config
from backend.schemas import SweepCreate
from worker.config import (
    EVALUATION_SETTING_KEYS,
    RunConfig,
    apply_overrides,
    reevaluation_config,
)
from worker.config.algorithms import ALGORITHMS


def queue_refusal(error: ValueError) -> InvalidRequest:
    """A 422 for a value ``db.queue`` refused (the request models keep within its limits, so
    this is a last line of defence; its message names the field)."""
    return InvalidRequest([error_item(["body"], str(error))])


def default_run_name(config: RunConfig) -> str:
    return f"{config.algorithm} rho_c={config.rho_c:g} seed {config.seed}"


def stored_config(config: dict[str, Any]) -> dict[str, Any]:
    """A stored run's config JSON in today's shape (RunConfig migrates older configs)."""
    try:
        return RunConfig.model_validate(config).model_dump(mode="json")
    except ValidationError:
        return copy.deepcopy(config)


def _merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``overrides`` applied: nested objects merge, other values replace."""
    merged = copy.deepcopy(base)
    for key, value in overrides.items():
        if (
            isinstance(value, dict)
            and isinstance(merged.get(key), dict)
            and key != "hyperparameters"
        ):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def _fitting(values: dict[str, Any], prefix: Location) -> RunConfig:
    """``validate_run_config(values)``; what does not fit is a 409 located under ``prefix``."""
    try:
        return validate_run_config(values)
    except ValidationError as error:
        raise StateConflict(validation_error_items(error, prefix)) from None


def cloned_config(source: dict[str, Any], overrides: BaseModel) -> RunConfig:
    """The config of a clone of a run whose stored config is ``source``.

    A re-evaluation's clone scores the same checkpoints: only its evaluation settings may change.
    """
    changes = given(overrides)
    source = stored_config(source)
    if source.get("reevaluation"):
        refused = [key for key in changes if key not in EVALUATION_SETTING_KEYS]
        if refused:
            message = (
                "a re-evaluation scores stored checkpoints; only "
                f"{', '.join(EVALUATION_SETTING_KEYS)} may change"
            )
            raise StateConflict(
                [error_item(["body", "overrides", key], message) for key in refused]
            )
    merged = _merge(source, changes)
    if "algorithm" in changes and changes["algorithm"] != source.get("algorithm"):
        # The old algorithm's hyperparameters mean nothing to the new one.
        merged["hyperparameters"] = copy.deepcopy(changes.get("hyperparameters", {}))
    return _fitting(merged, ("body", "overrides"))


def reevaluation_run_config(
    source: dict[str, Any], overrides: BaseModel, *, source_run_id: int, checkpoints: dict[str, str]
) -> tuple[RunConfig, dict[str, Any]]:
    """(config, dotted overrides) of a re-evaluation of run ``source_run_id``.

    An evaluation setting the run's policy cannot take (``sample`` for a greedy learner) is a
    409 naming ``overrides.<key>``.
    """
    changes = given(overrides)
    source = stored_config(source)
    changed = apply_overrides(source, changes)
    changed["reevaluation"] = {"source_run_id": source_run_id, "checkpoints": dict(checkpoints)}
    _fitting(changed, ("body", "overrides"))
    config = reevaluation_config(
        source, changes, source_run_id=source_run_id, checkpoints=checkpoints
    )
    return config, changes


def sweep_configs(request: SweepCreate, max_runs: int) -> list[RunConfig]:
    """Every grid cell as a validated config, algorithm-major, then rho_c, then seed."""
    if request.grid_size > max_runs:
        raise OverLimit(
            f"the grid has {request.grid_size} runs; this server takes at most {max_runs} "
            "(EMPC_MAX_SWEEP_RUNS)"
        )
    base = given(request.base)
    hyperparameters = given(request.hyperparameters)
    configs = []
    for algorithm in request.algorithms:
        values = {
            "total_steps": ALGORITHMS[algorithm].default_total_steps,
            **base,
            "algorithm": algorithm,
            "hyperparameters": hyperparameters.get(algorithm, {}),
            "rho_c": request.rho_c[0],
            "seed": request.seeds[0],
        }
        # Validate once per algorithm: what the base sets may not fit one of them (sample).
        try:
            validate_run_config(values)
        except ValidationError as error:
            raise InvalidRequest(validation_error_items(error, ("body", "base"))) from None
        for rho_c in request.rho_c:
            for seed in request.seeds:
                configs.append(RunConfig.model_validate({**values, "rho_c": rho_c, "seed": seed}))
    return configs
