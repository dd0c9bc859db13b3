"""Request and response bodies of the API (the OpenAPI document is generated from these)."""

from __future__ import annotations

import math
from datetime import UTC, datetime
from typing import Annotated, Any, Generic, TypeVar

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PlainSerializer,
    StringConstraints,
    field_validator,
)

from worker.config import MAX_ABS_VALUE, RunConfig
from worker.hyperparams import ALGORITHM_NAMES

MAX_ID = 2**31 - 1  # ids are 32-bit integers on PostgreSQL
NAME_MAX_CHARS = 200
TAG_MAX_CHARS = 50
MAX_TAGS = 20
# Tags are matched as whole JSON strings and joined with ";" in CSV files, hence the exclusions.
TAG_PATTERN = r'^[^\x00-\x1f\x7f",;\\]+$'
NAME_PATTERN = r"^[^\x00-\x1f\x7f]*$"


def _encodable(text: str) -> str:
    """Reject lone surrogates: they cannot be stored as UTF-8."""
    text.encode("utf-8")
    return text


def _iso_utc(value: datetime) -> str:
    if value.tzinfo is None:
        value = value.replace(tzinfo=UTC)
    return value.astimezone(UTC).isoformat().replace("+00:00", "Z")


UtcDatetime = Annotated[datetime, PlainSerializer(_iso_utc, return_type=str)]
RunName = Annotated[
    str, Field(max_length=NAME_MAX_CHARS, pattern=NAME_PATTERN), AfterValidator(_encodable)
]
Tag = Annotated[
    str,
    StringConstraints(strip_whitespace=True),  # " x " and "x" are one tag; "  " is none
    Field(min_length=1, max_length=TAG_MAX_CHARS, pattern=TAG_PATTERN),
    AfterValidator(_encodable),
]
TagList = Annotated[list[Tag], Field(max_length=MAX_TAGS)]

Item = TypeVar("Item")


class Page(BaseModel, Generic[Item]):
    items: list[Item]
    total: int
    limit: int
    offset: int


# --- runs --------------------------------------------------------------------------------


class Summary(BaseModel):
    """The final evaluation over its scored episodes; every value is null until the run
    succeeded (the test starts when ``evaluation.test_starts`` > 0, else the x0 episodes plus
    ``eval_random_episodes``; ``evaluation.summary_sets`` names them)."""

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)

    return_: float | None = Field(None, alias="return")
    cost: float | None = None
    A_f: float | None = None
    E_mpc: float | None = None
    mpc_solves: float | None = None
    mpc_time_s: float | None = None
    wall_time_s: float | None = None
    # population std over the final evaluation's episodes (null on runs from before it was kept)
    cost_std: float | None = None
    A_f_std: float | None = None
    E_mpc_std: float | None = None
    outcome_ok: float | None = Field(None, description="Scored episodes that stayed on the path.")
    outcome_off_path: float | None = Field(
        None, description="Scored episodes inside the band but with E_mpc > 1 (off the path)."
    )
    outcome_left_band: float | None = Field(
        None, description="Scored episodes that ended early: the car left the band."
    )
    validation_cost: float | None = Field(
        None, description="The final model's mean cost on the validation starts (if any)."
    )
    best_cost: float | None = Field(
        None, description="The checkpoint selected on validation starts, on the scored episodes."
    )
    best_A_f: float | None = None
    best_E_mpc: float | None = None


class RunOut(BaseModel):
    id: int
    name: str
    algorithm: str
    status: str
    progress: float
    cancel_requested: bool
    rho_c: float
    seed: int
    config: dict[str, Any]
    summary: Summary
    action_selection: str | None = Field(
        description="How the final evaluation chose actions (greedy or sample); null before."
    )
    evaluation: dict[str, Any] | None = Field(
        description="The final evaluation: action_selection, stale_prediction, summary_sets, "
        "models -> set -> aggregates (n, cost, cost_std, cost_median, ..., outcome counts)."
    )
    error: str | None
    tags: list[str]
    sweep_id: int | None
    source_run_id: int | None = Field(
        description="A re-evaluation: the run whose checkpoints it scores."
    )
    created_at: UtcDatetime
    started_at: UtcDatetime | None
    finished_at: UtcDatetime | None
    attempt: int
    environment: dict[str, Any] | None


class RunSubmission(RunConfig):
    """A RunConfig plus how to label the run."""

    name: RunName | None = Field(None, description="Shown in lists; default from the config.")
    tags: TagList = Field(default_factory=list, description="Free labels to filter by.")

    @field_validator("reevaluation")
    @classmethod
    def _no_reevaluation(cls, value: Any) -> Any:
        if value is not None:
            raise ValueError(REEVALUATION_ONLY_MESSAGE)
        return value

    def run_config(self) -> RunConfig:
        return RunConfig.model_validate(self.model_dump(exclude={"name", "tags"}))


REEVALUATION_ONLY_MESSAGE = (
    "set by POST /api/runs/{id}/evaluations only (re-evaluate a run's stored checkpoints there)"
)


class CloneRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: RunName | None = None
    tags: TagList | None = Field(None, description="Default: the source run's tags.")
    overrides: dict[str, Any] = Field(
        default_factory=dict, description="RunConfig fields to change (nested objects merge)."
    )


# Dotted RunConfig keys, as `empc evaluate --set` takes them.
OverrideKey = Annotated[
    str, Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_]+(\.[A-Za-z0-9_]+)*$")
]
MAX_OVERRIDES = 20


class EvaluationRequest(BaseModel):
    """A re-evaluation of a run's stored checkpoints with other evaluation settings."""

    model_config = ConfigDict(extra="forbid")

    overrides: Annotated[dict[OverrideKey, Any], Field(max_length=MAX_OVERRIDES)] = Field(
        default_factory=dict,
        description="Dotted RunConfig keys -> JSON values, e.g. "
        '{"evaluation.action_selection": "sample", "evaluation.test_starts": 50}; only '
        "evaluation settings (evaluation.*, eval_episodes, eval_random_episodes) may change.",
    )


class EvaluationEntry(BaseModel):
    """One evaluation of a run's policy: its own final evaluation or a re-evaluation run."""

    run_id: int
    name: str
    status: str
    error: str | None
    created_at: UtcDatetime
    finished_at: UtcDatetime | None
    action_selection: str | None
    settings: dict[str, Any] = Field(
        description="The run's evaluation settings: evaluation, eval_episodes, eval_random_episodes."
    )
    changed: dict[str, Any] = Field(
        description="Dotted settings that differ from the source run's (empty for its own)."
    )
    summary: Summary
    evaluation: dict[str, Any] | None


class EvaluationsOut(BaseModel):
    run_id: int
    reevaluable: bool = Field(description="Whether POST /api/runs/{id}/evaluations would queue.")
    reason: str | None = Field(description="Why the run cannot be re-evaluated, else null.")
    own: EvaluationEntry
    reevaluations: list[EvaluationEntry] = Field(description="Oldest first.")


class MessageError(BaseModel):
    detail: str


class FieldError(BaseModel):
    field: str = Field(description="Dotted path in the body or the query parameter's name.")
    loc: list[str | int]
    msg: str
    type: str


class FieldErrors(BaseModel):
    detail: list[FieldError]


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` for the given error status codes, in the project's error shapes."""
    descriptions = {
        401: "Token missing or wrong (the server has EMPC_API_TOKEN set).",
        404: "Unknown run or sweep.",
        409: "The run is in a state that does not allow this.",
        422: "Invalid input; each error names its field.",
        503: "Database unavailable; retry after Retry-After seconds.",
    }
    return {
        code: {
            "model": FieldErrors if code == 422 else MessageError,
            "description": descriptions[code],
        }
        for code in codes
    }


# --- episodes and traces -----------------------------------------------------------------


class EpisodeRow(BaseModel):
    episode: int
    env_step: int
    train_return: float | None
    A_f: float | None
    E_mpc: float | None
    length: int | None


class EvaluationRow(BaseModel):
    episode: int
    env_step: int
    eval_return: float | None
    cost: float | None
    A_f: float | None
    E_mpc: float | None
    mpc_solves: int | None
    mpc_time_s: float | None
    validation_cost: float | None = Field(
        None, description="Mean cost on the validation starts (null without validation starts)."
    )
    has_trace: bool


class EpisodesOut(BaseModel):
    run_id: int
    status: str
    progress: float
    items: list[EpisodeRow]
    evaluations: list[EvaluationRow]
    last_episode: int


class TraceOut(BaseModel):
    run_id: int
    episode: int
    original_points: int
    returned_points: int
    downsampled: bool
    fields: list[str]
    points: dict[str, list[float | None]]


# --- sweeps ------------------------------------------------------------------------------

FiniteRho = Annotated[float, Field(ge=0.0, le=1e3, allow_inf_nan=False)]
Seed = Annotated[int, Field(ge=0, le=2**31 - 1)]


def _no_duplicates(values: list[Any]) -> list[Any]:
    if len(set(values)) != len(values):
        raise ValueError("duplicate values")
    return values


class SweepCreate(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    name: Annotated[
        str,
        Field(min_length=1, max_length=NAME_MAX_CHARS, pattern=NAME_PATTERN),
        AfterValidator(_encodable),
    ]
    algorithms: Annotated[list[str], Field(min_length=1, max_length=len(ALGORITHM_NAMES))]
    rho_c: Annotated[list[FiniteRho], Field(min_length=1, max_length=500)]
    seeds: Annotated[list[Seed], Field(min_length=1, max_length=500)]
    base: dict[str, Any] = Field(
        default_factory=dict,
        description="RunConfig fields of every run (not algorithm, rho_c, seed, hyperparameters).",
    )
    hyperparameters: dict[str, dict[str, Any]] = Field(
        default_factory=dict, description="Per algorithm name: its hyperparameters."
    )
    tags: TagList = Field(default_factory=list)

    @field_validator("algorithms")
    @classmethod
    def _known_algorithms(cls, values: list[str]) -> list[str]:
        for value in values:
            if value not in ALGORITHM_NAMES:
                raise ValueError(
                    f"unknown algorithm {value!r}; known: {', '.join(ALGORITHM_NAMES)}"
                )
        return _no_duplicates(values)

    @field_validator("rho_c", "seeds")
    @classmethod
    def _unique(cls, values: list[Any]) -> list[Any]:
        return _no_duplicates(values)

    @field_validator("hyperparameters")
    @classmethod
    def _known_keys(cls, value: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        for key in value:
            if key not in ALGORITHM_NAMES:
                raise ValueError(f"unknown algorithm {key!r}")
        return value

    @property
    def grid_size(self) -> int:
        return len(self.algorithms) * len(self.rho_c) * len(self.seeds)


class SweepOut(BaseModel):
    id: int
    name: str
    created_at: UtcDatetime
    grid: dict[str, Any]
    run_ids: list[int]
    status_counts: dict[str, int]


class SweepCreated(BaseModel):
    sweep: SweepOut
    runs: list[RunOut]


# --- comparison --------------------------------------------------------------------------


class CompareRun(BaseModel):
    id: int
    name: str
    algorithm: str
    method: str = Field(description="Algorithm plus arm markers, e.g. periodic[k5], ddqn[k-obs].")
    rho_c: float
    seed: int
    status: str
    summary: Summary


class OutcomeSums(BaseModel):
    """Outcome counts summed over a cell's runs (null when none of them has counts)."""

    outcome_ok: float | None = None
    outcome_off_path: float | None = None
    outcome_left_band: float | None = None


class CompareCell(BaseModel):
    """The runs of one method at one rho_c (they differ only in seed): mean and std."""

    algorithm: str
    method: str
    rho_c: float
    n: int
    run_ids: list[int]
    mean: Summary
    std: Summary
    sum: OutcomeSums


class CompareMatrix(BaseModel):
    algorithms: list[str]
    methods: list[str] = Field(description="The matrix's columns, in Table I's algorithm order.")
    rho_c: list[float]
    cells: list[CompareCell]


class CompareOut(BaseModel):
    runs: list[CompareRun]
    matrix: CompareMatrix


# --- algorithms and health ---------------------------------------------------------------


class FormField(BaseModel):
    name: str
    type: str
    default: Any
    minimum: float | None
    maximum: float | None
    exclusive_minimum: float | None
    exclusive_maximum: float | None
    enum: list[str] | None
    items_type: str | None
    min_items: int | None
    max_items: int | None
    nullable: bool
    description: str


class ModelForm(BaseModel):
    schema_: dict[str, Any] = Field(alias="schema", serialization_alias="schema")
    fields: list[FormField]

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class AlgorithmOut(BaseModel):
    name: str
    description: str
    learned: bool
    default_total_steps: int
    hyperparameters: ModelForm


class AlgorithmsOut(BaseModel):
    items: list[AlgorithmOut]
    run_config: ModelForm


class HealthOut(BaseModel):
    status: str
    database: str
    auth_required: bool
    version: str


def finite_float(value: float | None) -> float | None:
    """``value`` when it is a finite, sane float, else None (for stored values of any origin)."""
    if value is None or not isinstance(value, int | float) or isinstance(value, bool):
        return None
    number = float(value)
    return number if math.isfinite(number) and abs(number) <= MAX_ABS_VALUE * 1e6 else None
