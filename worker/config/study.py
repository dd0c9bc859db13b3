"""Hyperparameter studies: what a study searches and how a trial becomes run configs.

Light on purpose (pydantic and ``worker.config.algorithms`` only): the API validates ``POST
/api/studies`` with it, ``empc study create`` too, and the worker builds each trial's run configs
with ``trial_config``. The Optuna side (storage, ask and tell, pruning) is ``db.studies``;
``docs/studies.md`` describes the whole feature.

A search space is a list of parameters, each a dict::

    {"name": "learning_rate", "type": "float", "low": 1e-6, "high": 1.0, "log": true}
    {"name": "batch_size", "type": "int", "low": 1, "high": 4096, "log": true}
    {"name": "normalize_advantage", "type": "categorical", "choices": [false, true]}

By default a study searches every hyperparameter of its algorithm that has a finite range
(numbers within their bounds, booleans and enumerations as choices; lists such as
``hidden_sizes`` are fixed, never searched), over the algorithm's own bounds (``GET
/api/algorithms``), on a log scale where the bounds span decades (``default_parameter``). A
request may restrict it to some hyperparameters, with narrower bounds or a list of choices.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from worker.config import RunConfig, validation_error_location
from worker.config.algorithms import ALGORITHMS, Location, located_error

MAX_TRIALS = 1000
MAX_PARALLEL_TRIALS = 32
MAX_SEEDS_PER_TRIAL = 10
MAX_CHOICES = 100
SAMPLERS: tuple[str, ...] = ("tpe", "random")
PRUNERS: tuple[str, ...] = ("median", "none")
# Bounds span decades when high / low reaches this: the default space searches them on a log scale.
LOG_SCALE_RATIO = 100.0
# A float bounded below by 0 (exclusive, e.g. a learning rate) is searched from high * this.
ZERO_BOUND_LOG_FRACTION = 1e-6
OBJECTIVE_VALIDATION = "validation_cost"  # mean cost on the validation starts
OBJECTIVE_COST = "cost"  # the final evaluation's cost (the run's summary cost)
# RunConfig fields a study sets itself: its config overrides may not.
STUDY_SET_FIELDS: tuple[str, ...] = (
    "algorithm",
    "rho_c",
    "seed",
    "hyperparameters",
    "reevaluation",
)

Choice = bool | int | float | str


class ParameterRequest(BaseModel):
    """One entry of a request's ``search_space``: narrower bounds, a scale or choices; every
    field optional (``{}``: the default range of that hyperparameter)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    low: float | None = Field(None, description="Lower bound (default: the algorithm's own).")
    high: float | None = Field(None, description="Upper bound (default: the algorithm's own).")
    log: bool | None = Field(
        None, description="Log scale (default: where the bounds span two decades or more)."
    )
    choices: list[Choice] | None = Field(
        None,
        min_length=1,
        max_length=MAX_CHOICES,
        description="Search these values only (instead of low/high).",
    )


class StudyRequest(BaseModel):
    """What a study is asked to do (the body of ``POST /api/studies``, ``empc study create``)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    name: str | None = Field(None, max_length=200, description="Default: from the algorithm.")
    algorithm: str = Field(description="A learned algorithm (GET /api/algorithms).")
    rho_c: float = Field(0.01, ge=0.0, le=1e3, description="Trigger cost of every trial's runs.")
    seed: int = Field(
        0, ge=0, le=2**31 - 1, description="First seed: the runs of a trial use seed, seed+1, ..."
    )
    config: dict[str, Any] = Field(
        default_factory=dict,
        description="Fixed RunConfig fields of every run (not algorithm, rho_c, seed, "
        "hyperparameters, reevaluation).",
    )
    hyperparameters: dict[str, Any] = Field(
        default_factory=dict, description="Fixed hyperparameters (not searched)."
    )
    search_space: dict[str, ParameterRequest] | None = Field(
        None,
        description="Hyperparameter name -> bounds or choices; null: every searchable "
        "hyperparameter over the algorithm's own bounds.",
    )
    n_trials: int = Field(20, ge=1, le=MAX_TRIALS, description="Trials to run (at most 1000).")
    parallel_trials: int = Field(
        4, ge=1, le=MAX_PARALLEL_TRIALS, description="Trials queued or running at the same time."
    )
    seeds_per_trial: int = Field(
        1, ge=1, le=MAX_SEEDS_PER_TRIAL, description="Runs per trial; the objective is their mean."
    )
    sampler: Literal["tpe", "random"] = Field("tpe", description="Optuna sampler.")
    sampler_seed: int | None = Field(
        None, ge=0, le=2**31 - 1, description="Seed of the sampler (null: random)."
    )
    pruner: Literal["median", "none"] = Field("median", description="Optuna pruner.")
    pruner_startup_trials: int = Field(
        5,
        ge=0,
        le=MAX_TRIALS,
        description="Median pruner: no pruning before this many trials finished.",
    )
    pruner_warmup_steps: int = Field(
        0,
        ge=0,
        le=1_000_000,
        description="Median pruner: no pruning at evaluations before this training episode.",
    )
    tags: list[str] = Field(default_factory=list, max_length=16, description="Tags of every run.")


@dataclass(frozen=True)
class StudyPlan:
    """A validated study request: what ``db.studies.create_study`` stores."""

    name: str
    algorithm: str
    rho_c: float
    base_config: dict[str, Any]  # full RunConfig JSON of the trials' first seed, default params
    overrides: dict[str, Any]  # the request's config and fixed hyperparameters, as given
    search_space: list[dict[str, Any]]
    objective: str
    n_trials: int
    parallel_trials: int
    seeds_per_trial: int
    sampler: str
    sampler_seed: int | None
    pruner: str
    pruner_startup_trials: int
    pruner_warmup_steps: int
    tags: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def learned_algorithms() -> tuple[str, ...]:
    return tuple(name for name, spec in ALGORITHMS.items() if spec.learned)


# --- the algorithm's own bounds ------------------------------------------------------------


def own_bounds(algorithm: str) -> dict[str, dict[str, Any]]:
    """Every searchable hyperparameter of ``algorithm``: its kind and bounds, from the same JSON
    schema ``GET /api/algorithms`` serves.

    ``{"type": "float"|"int", "low", "high", "low_exclusive", "high_exclusive"}`` for numbers
    with both bounds, ``{"type": "categorical", "choices"}`` for booleans and enumerations.
    """
    schema = ALGORITHMS[algorithm].hyperparameters.model_json_schema()
    found: dict[str, dict[str, Any]] = {}
    for name, prop in schema.get("properties", {}).items():
        kind = prop.get("type")
        if "enum" in prop:
            found[name] = {"type": "categorical", "choices": list(prop["enum"])}
        elif kind == "boolean":
            found[name] = {"type": "categorical", "choices": [False, True]}
        elif kind in ("integer", "number"):
            low = prop.get("minimum", prop.get("exclusiveMinimum"))
            high = prop.get("maximum", prop.get("exclusiveMaximum"))
            if low is None or high is None:
                continue
            found[name] = {
                "type": "int" if kind == "integer" else "float",
                "low": low,
                "high": high,
                "low_exclusive": "minimum" not in prop,
                "high_exclusive": "maximum" not in prop,
            }
    return found


def _inner(value: float, exclusive: bool, kind: str, upward: bool) -> float:
    """The closest searchable value to an (exclusive) bound."""
    if not exclusive:
        return value
    if kind == "int":
        return value + 1 if upward else value - 1
    return math.nextafter(value, math.inf if upward else -math.inf)


def default_parameter(name: str, bounds: Mapping[str, Any]) -> dict[str, Any]:
    """The default search range of one hyperparameter over its own ``bounds``.

    Numbers: log scale where the bounds span decades (high / low >= 100). A zero lower bound
    cannot be searched on a log scale: an integer is then searched from 1 (when its upper bound
    is >= 100), a float with an exclusive zero bound (a learning rate) from high * 1e-6; an
    inclusive zero of a float stays linear.
    """
    if bounds["type"] == "categorical":
        return {"name": name, "type": "categorical", "choices": list(bounds["choices"])}
    kind = bounds["type"]
    low = _inner(bounds["low"], bounds["low_exclusive"], kind, upward=True)
    high = _inner(bounds["high"], bounds["high_exclusive"], kind, upward=False)
    log = False
    if bounds["low"] == 0 and kind == "int" and high >= LOG_SCALE_RATIO:
        low, log = 1, True
    elif bounds["low"] == 0 and kind == "float" and bounds["low_exclusive"] and high > 0:
        low, log = high * ZERO_BOUND_LOG_FRACTION, True
    elif bounds["low"] != 0 and low > 0 and high / low >= LOG_SCALE_RATIO:
        log = True
    return _parameter(name, kind, low, high, log)


def _parameter(name: str, kind: str, low: float, high: float, log: bool) -> dict[str, Any]:
    if kind == "int":
        return {"name": name, "type": "int", "low": int(low), "high": int(high), "log": log}
    return {"name": name, "type": "float", "low": float(low), "high": float(high), "log": log}


def default_search_space(algorithm: str) -> list[dict[str, Any]]:
    return [default_parameter(name, bounds) for name, bounds in own_bounds(algorithm).items()]


# --- validating a request --------------------------------------------------------------------

Errors = list[tuple[Location, str, Any]]


def _check_choices(
    algorithm: str, name: str, bounds: Mapping[str, Any], choices: list[Choice], errors: Errors
) -> list[Choice]:
    model = ALGORITHMS[algorithm].hyperparameters
    kept: list[Choice] = []
    for index, choice in enumerate(choices):
        where: Location = ("search_space", name, "choices", index)
        if bounds["type"] == "int" and (isinstance(choice, bool) or not isinstance(choice, int)):
            errors.append((where, f"{name} is an integer hyperparameter", choice))
            continue
        try:
            model.model_validate({name: choice}, strict=bounds["type"] != "float")
        except ValidationError as error:
            message = f"outside {algorithm}'s own bounds: {error.errors()[0]['msg']}"
            errors.append((where, message, choice))
            continue
        if choice in kept:
            errors.append((where, "given twice", choice))
            continue
        kept.append(float(choice) if bounds["type"] == "float" else choice)
    return kept


def _check_range(
    algorithm: str, name: str, bounds: Mapping[str, Any], entry: ParameterRequest, errors: Errors
) -> dict[str, Any] | None:
    default = default_parameter(name, bounds)
    kind = bounds["type"]
    low = default["low"] if entry.low is None else entry.low
    high = default["high"] if entry.high is None else entry.high
    before = len(errors)
    for part, value in (("low", low), ("high", high)):
        if kind == "int" and not float(value).is_integer():
            errors.append((("search_space", name, part), f"{name} is an integer", value))
    own_low, own_high = bounds["low"], bounds["high"]
    low_ok = low > own_low if bounds["low_exclusive"] else low >= own_low
    high_ok = high < own_high if bounds["high_exclusive"] else high <= own_high
    relation_low = ">" if bounds["low_exclusive"] else ">="
    relation_high = "<" if bounds["high_exclusive"] else "<="
    if not low_ok:
        errors.append(
            (
                ("search_space", name, "low"),
                f"outside {algorithm}'s own bounds: {name} must be {relation_low} {own_low:g}",
                low,
            )
        )
    if not high_ok:
        errors.append(
            (
                ("search_space", name, "high"),
                f"outside {algorithm}'s own bounds: {name} must be {relation_high} {own_high:g}",
                high,
            )
        )
    if low > high:
        errors.append((("search_space", name, "high"), f"must be >= low ({low:g})", high))
    if entry.log is None:
        explicit = entry.low is not None or entry.high is not None
        log = (low > 0 and high / low >= LOG_SCALE_RATIO) if explicit else default["log"]
    else:
        log = entry.log
    if log and low <= 0:
        errors.append((("search_space", name, "log"), "a log scale needs low > 0", log))
    if len(errors) > before:
        return None
    return _parameter(name, kind, low, high, log)


def resolve_search_space(
    algorithm: str, requested: Mapping[str, ParameterRequest] | None, errors: Errors
) -> list[dict[str, Any]]:
    """The search space of a request (``None``: the default one); problems go to ``errors``."""
    searchable = own_bounds(algorithm)
    if requested is None:
        return default_search_space(algorithm)
    if not requested:
        errors.append((("search_space",), "empty: name at least one hyperparameter", {}))
        return []
    known = ALGORITHMS[algorithm].hyperparameters.model_fields
    space: list[dict[str, Any]] = []
    for name, entry in requested.items():
        if name not in known:
            message = f"not a hyperparameter of {algorithm}; known: {', '.join(sorted(searchable))}"
            errors.append((("search_space", name), message, name))
            continue
        bounds = searchable.get(name)
        if bounds is None:
            message = f"{name} cannot be searched (no finite range); fix it in hyperparameters"
            errors.append((("search_space", name), message, name))
            continue
        if entry.choices is not None:
            if entry.low is not None or entry.high is not None or entry.log is not None:
                message = "give either choices or low/high/log"
                errors.append((("search_space", name, "choices"), message, entry.choices))
                continue
            choices = _check_choices(algorithm, name, bounds, entry.choices, errors)
            if choices:
                space.append({"name": name, "type": "categorical", "choices": choices})
            continue
        if bounds["type"] == "categorical":
            if entry.low is not None or entry.high is not None or entry.log is not None:
                message = f"{name} takes choices ({bounds['choices']}), not low/high/log"
                errors.append((("search_space", name), message, name))
                continue
            space.append(default_parameter(name, bounds))
            continue
        parameter = _check_range(algorithm, name, bounds, entry, errors)
        if parameter is not None:
            space.append(parameter)
    return space


def resolve_study(request: StudyRequest | Mapping[str, Any]) -> StudyPlan:
    """A validated study plan; raises pydantic's ``ValidationError`` located at the request's
    field (``search_space.lr``, ``config.total_steps``, ``n_trials``, ...)."""
    if not isinstance(request, StudyRequest):
        request = StudyRequest.model_validate(request)
    errors: Errors = []
    algorithm = request.algorithm
    if algorithm not in ALGORITHMS or not ALGORITHMS[algorithm].learned:
        message = "not a learned algorithm; studies search: " + ", ".join(learned_algorithms())
        raise located_error("StudyRequest", [(("algorithm",), message, algorithm)])
    for key in request.config:
        if key in STUDY_SET_FIELDS:
            message = "set by the study (use algorithm, rho_c, seed, hyperparameters)"
            errors.append((("config", key), message, request.config[key]))
    space = resolve_search_space(algorithm, request.search_space, errors)
    searched = {parameter["name"] for parameter in space}
    for name in request.hyperparameters:
        if name in searched:
            message = "also in the search space: either fix it here or search it"
            errors.append((("hyperparameters", name), message, request.hyperparameters[name]))
    if errors:
        raise located_error("StudyRequest", errors)
    values = {
        "total_steps": ALGORITHMS[algorithm].default_total_steps,
        **{k: v for k, v in request.config.items() if k not in STUDY_SET_FIELDS},
        "algorithm": algorithm,
        "rho_c": request.rho_c,
        "seed": request.seed,
        "hyperparameters": dict(request.hyperparameters),
    }
    try:
        base = RunConfig.model_validate(values)
    except ValidationError as error:
        raise _relocated(error) from None
    objective = OBJECTIVE_VALIDATION if base.evaluation.validation_starts else OBJECTIVE_COST
    return StudyPlan(
        name=request.name or f"{algorithm} study (rho_c={request.rho_c:g})",
        algorithm=algorithm,
        rho_c=request.rho_c,
        base_config=base.model_dump(mode="json"),
        overrides={
            "config": dict(request.config),
            "hyperparameters": dict(request.hyperparameters),
        },
        search_space=space,
        objective=objective,
        n_trials=request.n_trials,
        parallel_trials=request.parallel_trials,
        seeds_per_trial=request.seeds_per_trial,
        sampler=request.sampler,
        sampler_seed=request.sampler_seed,
        pruner=request.pruner,
        pruner_startup_trials=request.pruner_startup_trials,
        pruner_warmup_steps=request.pruner_warmup_steps,
        tags=list(request.tags),
    )


def _relocated(error: ValidationError) -> ValidationError:
    """A RunConfig error of the base config, located in the request (``config.x``,
    ``hyperparameters.x``)."""
    located: Errors = []
    for item in error.errors():
        loc = tuple(item["loc"])
        if not loc or loc[0] != "hyperparameters":
            loc = ("config", *loc)
        located.append((loc, str(item["msg"]).removeprefix("Value error, "), item.get("input")))
    return located_error("StudyRequest", located)


# --- trials ------------------------------------------------------------------------------


def trial_config(
    base_config: Mapping[str, Any], params: Mapping[str, Any], seed: int
) -> dict[str, Any]:
    """The validated RunConfig JSON of one run of a trial: ``base_config`` with the trial's
    ``params`` as hyperparameters and ``seed``. Raises ``ValueError`` naming the field."""
    values = dict(base_config)
    values["hyperparameters"] = {**dict(base_config.get("hyperparameters") or {}), **params}
    values["seed"] = int(seed)
    try:
        return RunConfig.model_validate(values).model_dump(mode="json")
    except ValidationError as error:
        where, message = validation_error_location(error)
        raise ValueError(f"{where}: {message}") from None
