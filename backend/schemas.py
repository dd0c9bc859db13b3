"""Request and response bodies of the API (the OpenAPI document is generated from these)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from backend.run_models import (
    GREEDY_ACTION_SELECTIONS,
    GREEDY_LEARNERS,
    REEVALUATION_ONLY_MESSAGE,
    SWEEP_GRID_FIELDS,
    SWEEP_GRID_MESSAGE,
    TRAINING_SETTING_MESSAGE,
    CloneOverrides,
    Priority,
    ReevaluationOverrides,
    SweepBase,
    SweepHyperparameters,
    strict_body,
)
from backend.values import (
    MAX_ID,
    NAME_MAX_CHARS,
    NAME_PATTERN,
    TEXT_PATTERN,
    AlgorithmName,
    RunName,
    RunStatusName,
    TagList,
    UtcDatetime,
    unique_list,
)
from db.models import NOTES_MAX_CHARS
from worker.config import MAX_ABS_VALUE
from worker.config.algorithms import ALGORITHM_NAMES

__all__ = ["MAX_ID", "UtcDatetime"]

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
    guard_solves: float | None = Field(
        None, description="Mean solves per scored episode that the guard forced (guard.*)."
    )


class MethodParts(BaseModel):
    """What a run is an instance of (``worker.config.methods.method_parts``): runs of one method differ
    only in seed and rho_c."""

    method: str = Field(
        description="Algorithm plus arm markers, e.g. periodic[k5], ddqn[k-obs,rand20]."
    )
    baseline_setting: str | None = Field(
        description="A calibrated baseline's setting (k3, tracking_error=0.01, p=0.5); null for "
        "learners and always."
    )
    method_family: str = Field(
        description="The method without its baseline setting (periodic[v20t50] for "
        "periodic[k5,v20t50]): the runs among which a baseline's setting is calibrated."
    )
    observation: str = Field(
        description="paper, k-obs (plus steps-since-event) or features; '+norm' when normalised."
    )
    evaluation_protocol: str = Field(
        description="x0 without test starts, else v<V>t<T>; '+rand<N>' with N randomised starts."
    )


class RunOut(MethodParts):
    id: int
    name: str
    algorithm: str
    status: RunStatusName
    priority: int = Field(
        description="Queue priority: the queued run of highest priority is claimed first."
    )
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
        "mpc_backend (compiled or python) and mpc_backend_note, "
        "models -> set -> aggregates (n, cost, cost_std, cost_median, ..., outcome counts)."
    )
    error: str | None
    tags: list[str]
    notes: str = Field(description="What the run showed, in the user's words (Markdown text).")
    uuid: str | None = Field(
        description="The run's stable identity across databases (bundle export and import)."
    )
    sweep_id: int | None
    source_run_id: int | None = Field(
        description="A re-evaluation: the run whose checkpoints it scores."
    )
    created_at: UtcDatetime
    started_at: UtcDatetime | None
    finished_at: UtcDatetime | None
    attempt: int
    environment: dict[str, Any] | None


Notes = Annotated[
    str,
    Field(
        max_length=NOTES_MAX_CHARS,
        pattern=TEXT_PATTERN,
        description=f"Markdown text, at most {NOTES_MAX_CHARS} characters (shown as written).",
    ),
]


NonEmptyName = Annotated[str, Field(min_length=1, max_length=NAME_MAX_CHARS, pattern=NAME_PATTERN)]


class RunUpdate(BaseModel):
    """What ``PATCH /api/runs/{id}`` changes; absent (or null) fields keep their value."""

    model_config = ConfigDict(extra="forbid")

    name: NonEmptyName | None = Field(None, description="A new name.")
    tags: TagList | None = Field(None, description="The new tags (they replace the old ones).")
    notes: Notes | None = Field(
        None, description="The new notes (they replace the old ones; empty: none)."
    )


if TYPE_CHECKING:
    RunUpdateBody = RunUpdate
else:
    RunUpdateBody = strict_body(RunUpdate)


class CloneRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: RunName | None = None
    tags: TagList | None = Field(None, description="Default: the source run's tags.")
    priority: Priority | None = Field(None, description="Default: the source run's priority.")
    overrides: CloneOverrides = Field(
        default_factory=CloneOverrides,
        description="RunConfig fields to change (nested objects merge). Values that do not fit "
        "the source run (e.g. hyperparameters of another algorithm) are a 409.",
    )


class EvaluationRequest(BaseModel):
    """A re-evaluation of a run's stored checkpoints with other evaluation settings."""

    model_config = ConfigDict(extra="forbid")

    overrides: ReevaluationOverrides = Field(
        default_factory=ReevaluationOverrides,
        description="Dotted RunConfig keys -> JSON values, e.g. "
        '{"evaluation.action_selection": "sample", "evaluation.test_starts": 50}; only '
        "evaluation settings (evaluation.*, eval_episodes, eval_random_episodes) may change. "
        "A value the run's policy cannot take (sample for a greedy learner) is a 409.",
    )


# Request bodies are validated as JSON, strictly (``backend.run_models.strict_json``).
if TYPE_CHECKING:
    CloneBody = CloneRequest
    EvaluationBody = EvaluationRequest
else:
    CloneBody = strict_body(
        CloneRequest, {("overrides", "reevaluation"): REEVALUATION_ONLY_MESSAGE}
    )
    EvaluationBody = strict_body(EvaluationRequest, {("overrides", "*"): TRAINING_SETTING_MESSAGE})


class EvaluationEntry(BaseModel):
    """One evaluation of a run's policy: its own final evaluation or a re-evaluation run."""

    run_id: int
    name: str
    status: RunStatusName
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
    loc: list[str | int] = Field(
        description="pydantic's location, after where it is: body, query, path or header."
    )
    msg: str
    type: str


class FieldErrors(BaseModel):
    detail: list[FieldError]


ERROR_DESCRIPTIONS: dict[int, str] = {
    400: "The body is not UTF-8 text.",
    401: "Token missing or wrong (the server has EMPC_API_TOKEN set).",
    403: "A limit of the server's settings refuses the request.",
    404: "Unknown run, sweep, artifact, trace or trace field.",
    409: "The stored state does not allow this (the run's status, or values that do not fit it).",
    413: "The body is larger than EMPC_MAX_BODY_BYTES.",
    422: "The request does not match this document; each error names its field.",
    503: "Database unavailable; retry after Retry-After seconds.",
}


def error_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` for the given error status codes, in the project's error shapes."""
    shapes: dict[int, Any] = {422: FieldErrors, 409: MessageError | FieldErrors}
    return {
        code: {"model": shapes.get(code, MessageError), "description": ERROR_DESCRIPTIONS[code]}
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
    status: RunStatusName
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


def _sample_needs_a_stochastic_learner(schema: dict[str, Any]) -> None:
    """RunConfig's rule across the grid: no ``sample`` when a greedy learner is in it."""
    schema["anyOf"] = [
        {"properties": {"algorithms": {"items": {"not": {"enum": list(GREEDY_LEARNERS)}}}}},
        {
            "properties": {
                "base": {
                    "properties": {
                        "evaluation": {
                            "properties": {
                                "action_selection": {"enum": list(GREEDY_ACTION_SELECTIONS)}
                            }
                        }
                    }
                }
            }
        },
    ]


class SweepCreate(BaseModel):
    model_config = ConfigDict(
        extra="forbid", allow_inf_nan=False, json_schema_extra=_sample_needs_a_stochastic_learner
    )

    name: NonEmptyName
    algorithms: unique_list(  # type: ignore[valid-type]
        AlgorithmName, min_length=1, max_length=len(ALGORITHM_NAMES)
    )
    rho_c: unique_list(FiniteRho, min_length=1, max_length=500)  # type: ignore[valid-type]
    seeds: unique_list(Seed, min_length=1, max_length=500)  # type: ignore[valid-type]
    base: SweepBase = Field(
        default_factory=SweepBase,
        description="RunConfig fields of every run (not algorithm, rho_c, seed, hyperparameters).",
    )
    hyperparameters: SweepHyperparameters = Field(
        default_factory=SweepHyperparameters, description="Per algorithm name: its hyperparameters."
    )
    tags: TagList = Field(default_factory=list)

    @property
    def grid_size(self) -> int:
        return len(self.algorithms) * len(self.rho_c) * len(self.seeds)


if TYPE_CHECKING:
    SweepBody = SweepCreate
else:
    SweepBody = strict_body(
        SweepCreate,
        {
            **{("base", name): SWEEP_GRID_MESSAGE for name in SWEEP_GRID_FIELDS},
            ("base", "reevaluation"): REEVALUATION_ONLY_MESSAGE,
            ("hyperparameters", "*"): "not an algorithm; known: " + ", ".join(ALGORITHM_NAMES),
        },
    )


class SweepUpdate(BaseModel):
    """What ``PATCH /api/sweeps/{id}`` changes: the sweep's name."""

    model_config = ConfigDict(extra="forbid")

    name: NonEmptyName = Field(
        description="Unique among sweeps: planned grids find their sweep by name."
    )


if TYPE_CHECKING:
    SweepUpdateBody = SweepUpdate
else:
    SweepUpdateBody = strict_body(SweepUpdate)


class SweepOut(BaseModel):
    id: int
    name: str
    uuid: str | None = Field(description="The sweep's stable identity across databases.")
    created_at: UtcDatetime
    grid: dict[str, Any]
    run_ids: list[int]
    status_counts: dict[str, int]


class SweepCreated(BaseModel):
    sweep: SweepOut
    runs: list[RunOut]


# --- comparison --------------------------------------------------------------------------


class CompareRun(MethodParts):
    id: int
    name: str
    algorithm: str
    rho_c: float
    seed: int
    status: RunStatusName
    summary: Summary


class OutcomeSums(BaseModel):
    """Outcome counts summed over a cell's runs (null when none of them has counts)."""

    outcome_ok: float | None = None
    outcome_off_path: float | None = None
    outcome_left_band: float | None = None


class CompareCell(MethodParts):
    """The runs of one method at one rho_c (they differ only in seed): mean and std."""

    algorithm: str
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


class ConfigDiffRow(BaseModel):
    """A config key whose value differs among the compared runs."""

    key: str = Field(description="Dotted config key, e.g. hyperparameters.learning_rate.")
    values: list[Any] = Field(
        description="One JSON value per run, in the order of run_ids (null where absent)."
    )
    absent: list[int] = Field(description="The runs whose config lacks the key.")


class ConfigEqualKey(BaseModel):
    """A config key with the same value in every compared run."""

    key: str
    value: Any


class ConfigDiff(BaseModel):
    """Every config key (flattened, dotted: hyperparameters, scenario, evaluation, ...) of the
    compared runs, split into the keys whose values differ and those equal in all of them."""

    run_ids: list[int]
    differing: list[ConfigDiffRow] = Field(description="In the configs' key order.")
    equal: list[ConfigEqualKey] = Field(description="In the configs' key order.")


class CompareOut(BaseModel):
    runs: list[CompareRun]
    matrix: CompareMatrix
    config_diff: ConfigDiff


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
    variants: list[str] | None = Field(
        None,
        description="Fields of a discriminated union (scenario.path): the values of its "
        "selector (<union>.kind) this field belongs to; null: the field always applies.",
    )


class ModelForm(BaseModel):
    schema_: dict[str, Any] = Field(alias="schema", serialization_alias="schema")
    fields: list[FormField]

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class AlgorithmOut(BaseModel):
    name: str
    display_name: str = Field(description="The label people read (e.g. 'DDQN+LSTM+PER').")
    order: int = Field(
        description="Place in lists and tables, ascending (ties by name); plugins after the "
        "built-in algorithms unless they declare one."
    )
    family: str = Field(
        description="The kind of method: baseline, lstd, value, policy_gradient, actor_critic, "
        "imitation or other (worker.config.algorithms.ALGORITHM_FAMILIES)."
    )
    description: str
    learned: bool
    default_total_steps: int
    hyperparameters: ModelForm
    plugin: str | None = Field(
        None, description="The installed package of a plugin algorithm; null when built in."
    )


class UnavailableAlgorithmOut(BaseModel):
    """An installed trigger-policy plugin that failed to import or validate."""

    name: str = Field(description="The plugin's algorithm name (its entry point's name).")
    entry_point: str = Field(description="What the entry point names: 'module:attribute'.")
    distribution: str | None = Field(description="The installed package, when known.")
    reason: str = Field(description="Why it cannot be used: the error, one line.")


class AlgorithmsOut(BaseModel):
    items: list[AlgorithmOut]
    run_config: ModelForm
    unavailable: list[UnavailableAlgorithmOut] = Field(
        default_factory=list,
        description="Installed plugins that failed to load (docs/plugins.md); not in items.",
    )


class PaperCell(BaseModel):
    algorithm: str
    rho_c: float
    cost: float
    A_f: float
    E_mpc: float


class PaperTableOut(BaseModel):
    """Table I of the paper (``worker.config.paper``): its printed numbers, one cell per row."""

    source: str
    cells: list[PaperCell]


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
