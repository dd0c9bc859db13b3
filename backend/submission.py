"""Turning request bodies into validated ``RunConfig`` dicts, with 422s that name the field."""

from __future__ import annotations

import copy
from typing import Any

from fastapi import HTTPException
from pydantic import ValidationError

from backend.errors import validation_errors
from backend.schemas import REEVALUATION_ONLY_MESSAGE, SweepCreate
from worker.config import (
    EVALUATION_SETTING_KEYS,
    RunConfig,
    reevaluation_config,
    validation_error_location,
)
from worker.hyperparams import ALGORITHMS

# Fields a sweep sets per grid cell; its ``base`` may not set them.
SWEEP_GRID_FIELDS = frozenset({"algorithm", "rho_c", "seed", "hyperparameters"})


def stored_value_error(error: ValueError) -> HTTPException:
    """A 422 for a value ``db.queue`` refused; its messages start with the field name."""
    message = str(error)
    field, _, detail = message.partition(":")
    field = field.strip() if detail and " " not in field.strip() else "body"
    return HTTPException(
        422,
        [{"field": field, "loc": ["body", *field.split(".")], "msg": detail.strip() or message,
          "type": "value_error"}],
    )  # fmt: skip


def default_run_name(config: RunConfig) -> str:
    return f"{config.algorithm} rho_c={config.rho_c:g} seed {config.seed}"


def validate_config(values: dict[str, Any], prefix: tuple[str, ...]) -> RunConfig:
    """``RunConfig.model_validate(values)``; errors become a 422 with fields under ``prefix``."""
    try:
        return RunConfig.model_validate(values)
    except ValidationError as error:
        raise HTTPException(
            422, validation_errors(error.errors(), prefix=("body", *prefix))
        ) from None


def merge_overrides(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``overrides`` applied: nested objects merge, other values replace."""
    merged = copy.deepcopy(base)
    for key, value in overrides.items():
        if (
            isinstance(value, dict)
            and isinstance(merged.get(key), dict)
            and key != "hyperparameters"
        ):
            merged[key] = merge_overrides(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def cloned_config(source: dict[str, Any], overrides: dict[str, Any]) -> RunConfig:
    if "reevaluation" in overrides:
        raise override_error("reevaluation", REEVALUATION_ONLY_MESSAGE)
    if source.get("reevaluation"):
        # A clone of a re-evaluation evaluates the same checkpoints: only evaluation settings
        # may change, as for POST /api/runs/{id}/evaluations.
        for key in overrides:
            if key not in EVALUATION_SETTING_KEYS:
                raise override_error(
                    key,
                    "a re-evaluation scores stored checkpoints; only "
                    f"{', '.join(EVALUATION_SETTING_KEYS)} may change",
                )
    merged = merge_overrides(source, overrides)
    if "algorithm" in overrides and overrides["algorithm"] != source.get("algorithm"):
        # The old algorithm's hyperparameters mean nothing to the new one.
        merged["hyperparameters"] = copy.deepcopy(overrides.get("hyperparameters", {}))
    return validate_config(merged, ("overrides",))


def override_error(key: str, message: str) -> HTTPException:
    """A 422 on ``overrides.<key>`` (``key`` dotted), in the shape of validation errors."""
    return HTTPException(
        422,
        [{"field": f"overrides.{key}", "loc": ["body", "overrides", *key.split(".")],
          "msg": message, "type": "value_error"}],
    )  # fmt: skip


def reevaluation_run_config(
    source: dict[str, Any],
    overrides: dict[str, Any],
    *,
    source_run_id: int,
    checkpoints: dict[str, str],
) -> RunConfig:
    """The config of a re-evaluation of run ``source_run_id`` (its stored config ``source``).

    A refused override (a training setting) or a bad value is a 422 naming ``overrides.<key>``.
    """
    try:
        return reevaluation_config(
            source, overrides, source_run_id=source_run_id, checkpoints=checkpoints
        )
    except ValidationError as error:
        where, message = validation_error_location(error)
        raise override_error(where, message) from None
    except ValueError as error:  # "<dotted key>: message"
        where, _, message = str(error).partition(": ")
        raise override_error(where, message or str(error)) from None


def sweep_configs(request: SweepCreate, max_runs: int) -> list[RunConfig]:
    """Every grid cell as a validated config, algorithm-major, then rho_c, then seed."""
    if request.grid_size > max_runs:
        raise HTTPException(
            422,
            [
                {
                    "field": "grid",
                    "loc": ["body", "grid"],
                    "msg": f"the grid has {request.grid_size} runs; at most {max_runs} are allowed",
                    "type": "value_error",
                }
            ],
        )
    forbidden = sorted(SWEEP_GRID_FIELDS & request.base.keys())
    if forbidden:
        name = forbidden[0]
        raise HTTPException(
            422,
            [
                {
                    "field": f"base.{name}",
                    "loc": ["body", "base", name],
                    "msg": "set by the sweep grid (use algorithms, rho_c, seeds, hyperparameters)",
                    "type": "value_error",
                }
            ],
        )
    configs = []
    for algorithm in request.algorithms:
        hyperparameters = request.hyperparameters.get(algorithm, {})
        values = {
            "total_steps": ALGORITHMS[algorithm].default_total_steps,
            **request.base,
            "algorithm": algorithm,
            "hyperparameters": hyperparameters,
        }
        # Validate once per algorithm so an error names base.* or hyperparameters.<algorithm>.*
        try:
            RunConfig.model_validate(
                {**values, "rho_c": request.rho_c[0], "seed": request.seeds[0]}
            )
        except ValidationError as error:
            raise HTTPException(422, _sweep_errors(error, algorithm)) from None
        for rho_c in request.rho_c:
            for seed in request.seeds:
                configs.append(RunConfig.model_validate({**values, "rho_c": rho_c, "seed": seed}))
    return configs


def _sweep_errors(error: ValidationError, algorithm: str) -> list[dict[str, Any]]:
    shaped = validation_errors(error.errors(), prefix=("body", "base"))
    for entry in shaped:
        if entry["field"].startswith("base.hyperparameters"):
            rest = entry["field"].removeprefix("base.hyperparameters")
            entry["field"] = f"hyperparameters.{algorithm}{rest}"
            entry["loc"] = [
                "body",
                "hyperparameters",
                algorithm,
                *[p for p in rest.split(".") if p],
            ]
    return shaped
