"""Run configs as the API takes them: one model per algorithm, so that the OpenAPI document states
every rule ``RunConfig`` enforces and every refusal names its field.

``RunConfig`` (``worker/config/__init__.py``) checks some rules in model validators that see the
whole config (an algorithm's hyperparameters, ``sample`` only for stochastic learners). A JSON
schema of ``RunConfig`` cannot say them. Here each algorithm gets a model whose fields carry those
rules as types (its hyperparameter model, its allowed action selections). The rules inside one
part (the steps-since-event flag only with the paper observation, the threshold's ``max_steps``
with its variant, non-negative noise) live in that part's model, with their JSON schema and a
located error, so they are stated once. ``validate_run_config`` validates with the algorithm's
model first, then with ``RunConfig`` itself, which stays the authority: every RunConfig error
carries its field's location, and a schema-valid request it refuses is what
tests/api/test_openapi_property.py would find.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Annotated, Any, TypeVar, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    TypeAdapter,
    ValidationError,
    WrapValidator,
    create_model,
    field_validator,
)
from pydantic.fields import FieldInfo
from pydantic_core import InitErrorDetails, PydanticCustomError

from backend.values import RunName, TagList, literal
from db.models import DEFAULT_PRIORITY, PRIORITY_LIMIT
from worker.config import (
    EVALUATION_SETTING_KEYS,
    EvaluationConfig,
    ReevaluationSource,
    RunConfig,
    StrictModel,
)
from worker.config.algorithms import (
    ALGORITHM_NAMES,
    ALGORITHMS,
    STOCHASTIC_POLICY_ALGORITHMS,
    Hyperparameters,
    Location,
    located_error,
)
from worker.config.grids.planning import BASELINE_SECONDS, PAPER_BUDGET_SECONDS

Model = TypeVar("Model", bound=BaseModel)

# Learned policies that act greedily on Q values: "sample" is refused for them.
GREEDY_LEARNERS: tuple[str, ...] = tuple(
    name
    for name, spec in ALGORITHMS.items()
    if spec.learned and name not in STOCHASTIC_POLICY_ALGORITHMS
)
GREEDY_ACTION_SELECTIONS: tuple[str, ...] = ("auto", "greedy")
REEVALUATION_ONLY_MESSAGE = (
    "set by POST /api/runs/{id}/evaluations only (re-evaluate a run's stored checkpoints there)"
)
PRIORITY_DESCRIPTION = (
    "Queue priority: workers claim the queued run of highest priority first, the oldest among "
    "equal ones. Grid runs (POST /api/reproduce) get their expected seconds "
    f"({BASELINE_SECONDS:g} for a baseline, up to {max(PAPER_BUDGET_SECONDS.values()):g} for a "
    f"learner at its paper budget); default {DEFAULT_PRIORITY}."
)
Priority = Annotated[
    int, Field(ge=-PRIORITY_LIMIT, le=PRIORITY_LIMIT, description=PRIORITY_DESCRIPTION)
]
# The fields a submission adds to its RunConfig.
SUBMISSION_FIELDS: tuple[str, ...] = ("name", "tags", "priority")
# Fields a sweep sets per grid cell; its ``base`` may not set them.
SWEEP_GRID_FIELDS: tuple[str, ...] = ("algorithm", "rho_c", "seed", "hyperparameters")


def rebuilt(
    error: ValidationError,
    prefix: Location = (),
    messages: Mapping[Location, str] | None = None,
) -> ValidationError:
    """``error`` with every location under ``prefix``; ``messages``: the message of an unknown
    key (an ``extra_forbidden`` error) at that location (``"*"`` as its last part: any key
    there)."""
    details: list[InitErrorDetails] = []
    for item in error.errors():
        loc = (*prefix, *item["loc"])
        hint = None
        if item["type"] == "extra_forbidden" and messages and loc:
            hint = messages.get(loc) or messages.get((*loc[:-1], "*"))
        detail = InitErrorDetails(type=item["type"], loc=loc, input=item.get("input"))
        if hint or item["type"] == "value_error" or not item.get("ctx"):
            detail["type"] = PydanticCustomError(item["type"], hint or _text(item))
        else:
            detail["ctx"] = item["ctx"]
        details.append(detail)
    return ValidationError.from_exception_data(error.title, details)


def relocated(error: ValidationError, prefix: Location) -> ValidationError:
    """``error`` with every location under ``prefix``."""
    return rebuilt(error, prefix)


def _text(item: Any) -> str:
    cause = (item.get("ctx") or {}).get("error")
    return str(cause) if isinstance(cause, Exception) else str(item["msg"])


def _drop_defaults(schema: dict[str, Any]) -> None:
    """Optional fields of an override object have no default: absent means "keep"."""
    for prop in schema.get("properties", {}).values():
        prop.pop("default", None)


class GreedyEvaluationConfig(EvaluationConfig):
    """``EvaluationConfig`` of a learner without a stochastic policy: never ``sample``."""

    action_selection: literal(GREEDY_ACTION_SELECTIONS) = Field(  # type: ignore[valid-type]
        "auto",
        description="auto or greedy: this policy acts greedily on its Q values (sample needs a "
        "stochastic policy: " + ", ".join(STOCHASTIC_POLICY_ALGORITHMS) + ").",
    )


def hyperparameter_model(algorithm: str) -> type[Hyperparameters]:
    return ALGORITHMS[algorithm].hyperparameters


# --- request bodies: JSON types, as the schema says ------------------------------------------


def _json_ready(value: Any, loc: Location, unstorable: list[tuple[Location, str, Any]]) -> Any:
    """A parsed body as strict JSON validation takes it: integral floats as ints (JSON Schema's
    integers include 1.0), and the strings UTF-8 cannot hold noted."""
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            unstorable.append((loc, "the text cannot be stored as UTF-8 (a lone surrogate)", value))
        return value
    if isinstance(value, dict):
        return {key: _json_ready(item, (*loc, key), unstorable) for key, item in value.items()}
    if isinstance(value, list):
        return [_json_ready(item, (*loc, i), unstorable) for i, item in enumerate(value)]
    return value


KeyHints = Mapping[Location, str]  # location of a refused key ("*": any key there) -> message


def strict_json(model: type[Model], values: Any, hints: KeyHints | None = None) -> Model:
    """``values`` (a parsed JSON body) validated as JSON, strictly: a number is no boolean, a
    boolean no number and a number no string, exactly as the JSON schema says (pydantic's lax
    mode would take ``true`` for an integer). ``hints``: messages for refused keys.

    Models validated so have no model-level before/wrap validators: pydantic would validate
    what they return in Python mode, where a strict tuple takes no JSON array.
    """
    unstorable: list[tuple[Location, str, Any]] = []
    ready = _json_ready(values, (), unstorable)
    if unstorable:
        raise located_error(model.__name__, unstorable)
    try:
        return model.model_validate_json(json.dumps(ready, allow_nan=True), strict=True)
    except ValidationError as error:
        raise rebuilt(error, messages=hints) if hints else error from None


def strict_body(model: type[Model], hints: KeyHints | None = None) -> Any:
    """``model`` as a request body type, validated by ``strict_json``."""

    def validate(values: Any, handler: Any) -> Model:
        if isinstance(values, dict):
            return strict_json(model, values, hints)
        return handler(values)  # a model, or not an object

    return Annotated[model, WrapValidator(validate)]


# --- one model per algorithm -------------------------------------------------------------


def _fields(exclude: tuple[str, ...] = ()) -> dict[str, Any]:
    """RunConfig's fields as ``create_model`` definitions."""
    return {
        name: (info.annotation, info)
        for name, info in RunConfig.model_fields.items()
        if name not in exclude
    }


def _title(algorithm: str) -> str:
    return "".join(part.capitalize() for part in algorithm.split("_"))


def _config_model(algorithm: str) -> type[StrictModel]:
    spec = ALGORITHMS[algorithm]
    hyper = hyperparameter_model(algorithm)
    evaluation = GreedyEvaluationConfig if algorithm in GREEDY_LEARNERS else EvaluationConfig
    fields = _fields()
    fields["algorithm"] = (literal((algorithm,)), Field(description=spec.description))
    fields["hyperparameters"] = (
        hyper,
        Field(default_factory=hyper, description="Missing ones take their defaults."),
    )
    fields["evaluation"] = (evaluation, Field(default_factory=evaluation))
    reevaluation: Any = ReevaluationSource | None if spec.learned else None
    fields["reevaluation"] = (reevaluation, RunConfig.model_fields["reevaluation"])
    return create_model(
        f"{_title(algorithm)}RunConfig",
        __base__=StrictModel,
        __doc__=f"A RunConfig of algorithm {algorithm}.",
        **fields,
    )


def _no_reevaluation(cls: type, value: Any) -> Any:
    if value is not None:
        raise ValueError(REEVALUATION_ONLY_MESSAGE)
    return value


def _submission_model(config_model: type[StrictModel], algorithm: str) -> type[StrictModel]:
    return create_model(
        f"{_title(algorithm)}RunSubmission",
        __base__=config_model,
        __doc__=f"A run of algorithm {algorithm} to queue: its RunConfig, a name, tags and a "
        "queue priority.",
        __validators__={
            "_no_reevaluation": field_validator("reevaluation", mode="before")(_no_reevaluation)
        },
        name=(RunName | None, Field(None, description="Shown in lists; default from the config.")),
        tags=(TagList, Field(default_factory=list, description="Free labels to filter by.")),
        priority=(Priority, Field(DEFAULT_PRIORITY)),
        reevaluation=(None, Field(None, description=REEVALUATION_ONLY_MESSAGE)),
    )


CONFIG_MODELS: dict[str, type[StrictModel]] = {a: _config_model(a) for a in ALGORITHM_NAMES}
SUBMISSION_MODELS: dict[str, type[StrictModel]] = {
    a: _submission_model(CONFIG_MODELS[a], a) for a in ALGORITHM_NAMES
}
_ALGORITHM = TypeAdapter(literal(ALGORITHM_NAMES))


def dispatch(models: Mapping[str, type[Model]], values: Any, *, strict: bool = False) -> Model:
    """``values`` validated by the model of its ``algorithm`` (errors keep their locations);
    ``strict``: as a request body is (``strict_json``)."""
    if isinstance(values, BaseModel):
        return values  # type: ignore[return-value]
    if not isinstance(values, dict):
        raise ValidationError.from_exception_data(
            "RunConfig",
            [
                InitErrorDetails(
                    type="model_type", loc=(), input=values, ctx={"class_name": "RunConfig"}
                )
            ],
        )
    if "algorithm" not in values:
        raise ValidationError.from_exception_data(
            "RunConfig", [InitErrorDetails(type="missing", loc=("algorithm",), input=values)]
        )
    try:
        algorithm = _ALGORITHM.validate_python(values["algorithm"])
    except ValidationError as error:
        raise relocated(error, ("algorithm",)) from None
    if strict:
        return strict_json(models[algorithm], values)
    return models[algorithm].model_validate(values)


def _dispatch_submission(values: Any, _handler: Any) -> BaseModel:
    return dispatch(SUBMISSION_MODELS, values, strict=True)


# POST /api/runs: the schema is a oneOf by algorithm; validation picks the algorithm's model, so
# locations never carry a union tag.
if TYPE_CHECKING:
    RunSubmission = StrictModel
else:
    RunSubmission = Annotated[
        Union[tuple(SUBMISSION_MODELS.values())],  # noqa: UP007
        Discriminator("algorithm"),
        WrapValidator(_dispatch_submission),
    ]


def submission_config(submission: BaseModel) -> RunConfig:
    """The RunConfig of a validated submission (without its name, tags and priority)."""
    return validate_run_config(submission.model_dump(mode="json", exclude=set(SUBMISSION_FIELDS)))


def validate_run_config(values: Mapping[str, Any]) -> RunConfig:
    """A config JSON validated by its algorithm's model, then by RunConfig (the authority).

    Raises pydantic's ValidationError: located by the algorithm's model, or RunConfig's own.
    """
    config = dispatch(CONFIG_MODELS, dict(values))
    return RunConfig.model_validate(config.model_dump(mode="json"))


# --- partial configs: sweep bases, clone and re-evaluation overrides ---------------------------


SWEEP_GRID_MESSAGE = "set by the sweep grid (use algorithms, rho_c, seeds, hyperparameters)"
TRAINING_SETTING_MESSAGE = (
    "the policy was trained with this setting; a re-evaluation may only change "
    + ", ".join(EVALUATION_SETTING_KEYS)
)

SweepBase: type[StrictModel] = create_model(
    "SweepBase",
    __base__=StrictModel,
    __doc__="RunConfig fields every run of the sweep shares (the grid sets algorithm, rho_c, "
    "seed and hyperparameters).",
    **_fields(exclude=(*SWEEP_GRID_FIELDS, "reevaluation")),
)


SweepHyperparameters: type[StrictModel] = create_model(  # type: ignore[call-overload]
    "SweepHyperparameters",
    __base__=StrictModel,
    __doc__="Per algorithm of the sweep: its hyperparameters (missing ones take defaults).",
    **{
        name: (hyperparameter_model(name), Field(default_factory=hyperparameter_model(name)))
        for name in ALGORITHM_NAMES
    },
)


def _optional(annotation: Any, info: FieldInfo, **extra: Any) -> tuple[Any, FieldInfo]:
    """The field with its constraints and no default (absent: not changed)."""
    return (
        Annotated[(annotation, *info.metadata)] if info.metadata else annotation,
        Field(None, description=info.description, **extra),
    )


def _clone_fields() -> dict[str, Any]:
    fields = _fields(exclude=("reevaluation",))
    for name, (annotation, info) in list(fields.items()):
        fields[name] = _optional(annotation, info)
    fields["algorithm"] = (
        literal(ALGORITHM_NAMES),
        Field(
            None,
            description="Another algorithm: "
            "its hyperparameters start from the defaults (or the given ones).",
        ),
    )
    fields["hyperparameters"] = (
        dict[str, Any],
        Field(None, description="Replace the hyperparameters (checked against the algorithm)."),
    )
    return fields


class _Overrides(StrictModel):
    """An override object: absent fields keep the source's values (hence no defaults shown)."""

    model_config = ConfigDict(json_schema_extra=_drop_defaults)


CloneOverrides: type[StrictModel] = create_model(
    "CloneOverrides",
    __base__=_Overrides,
    __doc__="RunConfig fields to change; nested objects merge into the source run's.",
    **_clone_fields(),
)


def _reevaluation_fields() -> dict[str, Any]:
    """Dotted keys of the evaluation settings (``worker.config.EVALUATION_SETTING_KEYS``)."""
    fields: dict[str, Any] = {}
    for key in EVALUATION_SETTING_KEYS:
        info = RunConfig.model_fields[key]
        fields[key] = _optional(info.annotation, info)
        model = info.annotation
        if isinstance(model, type) and issubclass(model, BaseModel):
            for name, sub in model.model_fields.items():
                fields[f"{key}__{name}"] = _optional(sub.annotation, sub, alias=f"{key}.{name}")
    return fields


ReevaluationOverrides: type[StrictModel] = create_model(
    "ReevaluationOverrides",
    __base__=_Overrides,
    __doc__="Evaluation settings to change, by dotted RunConfig key (`empc evaluate --set`).",
    **_reevaluation_fields(),
)


def given(model: BaseModel) -> dict[str, Any]:
    """The fields a partial model (sweep base, overrides) was given, as JSON, by alias."""
    return model.model_dump(mode="json", exclude_unset=True, by_alias=True)
