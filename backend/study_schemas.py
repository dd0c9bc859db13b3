"""Request and response models of ``/api/studies`` (hyperparameter studies, docs/studies.md).

The body's rules that a JSON schema can state are in it (learned algorithms only, the config's
fields and bounds as a sweep's ``base``, ``n_trials`` at most 1000, ...); the ones that depend
on the algorithm (which hyperparameters exist, their own bounds, ``low <= high``) are checked by
``worker.config.study.resolve_study`` and refused with a 422 naming the field.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, Field

from backend.run_models import SweepBase, strict_body
from backend.values import RunName, TagList, UtcDatetime, literal
from worker.config.study import StudyRequest, learned_algorithms

LEARNED_ALGORITHMS = learned_algorithms()


class StudyCreate(StudyRequest):
    """A study to start: every field but ``algorithm`` has a default. The fields and bounds are
    ``StudyRequest``'s; these override the ones a schema can state more precisely (learned
    algorithms only, the config as a sweep's ``base``, run names and tags as the runs' own)."""

    name: RunName | None = Field(None, description="Default: from the algorithm and rho_c.")
    algorithm: literal(LEARNED_ALGORITHMS) = Field(  # type: ignore[valid-type]
        description="The learner whose hyperparameters are searched."
    )
    config: SweepBase = Field(  # type: ignore[assignment]
        default_factory=SweepBase,
        description="Fixed RunConfig fields of every run (not algorithm, rho_c, seed, "
        "hyperparameters); total_steps defaults to the algorithm's paper budget.",
    )
    tags: TagList = Field(default_factory=list, max_length=16)


if TYPE_CHECKING:
    StudyBody = StudyCreate
else:
    StudyBody = strict_body(StudyCreate)


class SearchParameterOut(BaseModel):
    name: str
    type: Literal["float", "int", "categorical"]
    low: float | None = None
    high: float | None = None
    log: bool | None = None
    choices: list[bool | int | float | str] | None = None


class StudyOut(BaseModel):
    id: int
    uuid: str
    name: str
    algorithm: str
    rho_c: float
    status: Literal["running", "stopped", "completed"]
    objective: Literal["validation_cost", "cost"] = Field(
        description="What is minimised: the mean over a trial's runs of this summary value."
    )
    n_trials: int
    parallel_trials: int
    seeds_per_trial: int
    sampler: str
    sampler_seed: int | None
    pruner: str
    pruner_startup_trials: int
    pruner_warmup_steps: int
    tags: list[str]
    trials_asked: int
    trial_counts: dict[str, int] = Field(description="Trials by state.")
    best_value: float | None
    best_trial: int | None
    search_space: list[SearchParameterOut]
    overrides: dict[str, Any] = Field(description="The fixed config and hyperparameters given.")
    optuna_study_name: str
    created_at: UtcDatetime
    finished_at: UtcDatetime | None


class TrialRunOut(BaseModel):
    run_id: int | None = Field(description="Null once the run was deleted.")
    status: str | None
    value: float | None = Field(description="The run's objective value, once it succeeded.")


class IntermediateOut(BaseModel):
    step: int = Field(description="The training episode the evaluation followed.")
    value: float


class StudyTrialOut(BaseModel):
    number: int
    state: Literal["running", "complete", "pruned", "failed"]
    params: dict[str, Any]
    value: float | None
    intermediate: list[IntermediateOut]
    pruned_step: int | None
    error: str | None
    runs: list[TrialRunOut]
    created_at: UtcDatetime
    finished_at: UtcDatetime | None


class StudyDetailOut(StudyOut):
    trials: list[StudyTrialOut]
    best_params: dict[str, Any] | None
    best_run_id: int | None
    best_config: dict[str, Any] | None = Field(
        description="RunConfig of the best run: queue it as a run, or as a sweep over seeds."
    )
    importances: dict[str, float] | None = Field(
        description="Parameter importances (Optuna's PED-ANOVA) once 3 trials completed."
    )
