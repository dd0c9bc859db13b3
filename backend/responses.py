"""Rows of the read layer (``db.queries``) turned into response bodies.

Every number read from the database passes ``finite_float`` so no stored value can break a
response. Nothing here queries on its own account but what a body needs (a sweep's members, a
run's re-evaluations); the routers fetch rows with ``db.queries`` and hand them over.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from backend.schemas import (
    EpisodeRow,
    EvaluationEntry,
    EvaluationRow,
    EvaluationsOut,
    RunOut,
    Summary,
    SweepOut,
    finite_float,
)
from db import evaluations, queries
from db.errors import ReevaluationRefused
from db.models import SUMMARY_COLUMNS, EpisodeMetric, EvaluationEpisode, Run, Sweep
from worker.config import EVALUATION_SETTING_KEYS, RunConfig
from worker.config.algorithms import ALGORITHMS
from worker.config.methods import method_parts

SUMMARY_KEYS: tuple[str, ...] = tuple(SUMMARY_COLUMNS)
OUTCOME_KEYS: tuple[str, ...] = ("outcome_ok", "outcome_off_path", "outcome_left_band")


def finite_int(value: Any) -> int | None:
    return (
        int(value) if isinstance(value, int | np.integer) and not isinstance(value, bool) else None
    )


def json_object(value: Any) -> dict[str, Any] | None:
    """A stored JSON object, or None for anything else.

    Values come from a JSON column, so they are JSON types; NaN or infinities in them (which
    Python's JSON parser accepts) are written as null by the response serialiser.
    """
    return value if isinstance(value, dict) else None


# --- runs --------------------------------------------------------------------------------


def summary_of(run: Run) -> Summary:
    return Summary.model_validate(
        {key: finite_float(getattr(run, column.key)) for key, column in SUMMARY_COLUMNS.items()}
    )


def action_selection_of(evaluation: dict[str, Any] | None) -> str | None:
    value = (evaluation or {}).get("action_selection")
    return value if isinstance(value, str) else None


def method_of(run: Run) -> dict[str, Any]:
    """``worker.config.methods.method_parts`` of the run: its method and the parts of the label."""
    return method_parts(run.algorithm, json_object(run.config))


def run_out(run: Run) -> RunOut:
    tags = run.tags if isinstance(run.tags, list) else []
    evaluation = json_object(run.evaluation)
    return RunOut(
        id=run.id,
        name=run.name or "",
        algorithm=run.algorithm,
        **method_of(run),
        status=run.status,
        priority=finite_int(run.priority) or 0,
        progress=finite_float(run.progress) or 0.0,
        cancel_requested=bool(run.cancel_requested),
        rho_c=finite_float(run.rho_c) or 0.0,
        seed=run.seed,
        config=json_object(run.config) or {},
        summary=summary_of(run),
        action_selection=action_selection_of(evaluation),
        evaluation=evaluation,
        error=run.error,
        tags=[str(tag) for tag in tags],
        notes=run.notes or "",
        uuid=run.uuid,
        sweep_id=run.sweep_id,
        source_run_id=run.source_run_id,
        created_at=run.created_at,
        started_at=run.started_at,
        finished_at=run.finished_at,
        attempt=run.attempt,
        environment=json_object(run.environment),
    )


# --- episodes ----------------------------------------------------------------------------


def episode_row(metric: EpisodeMetric) -> EpisodeRow | None:
    if metric.train_return is None and metric.length is None:
        return None  # an evaluation stored without its training episode
    return EpisodeRow(
        episode=metric.episode,
        env_step=metric.env_step,
        train_return=finite_float(metric.train_return),
        A_f=finite_float(metric.A_f),
        E_mpc=finite_float(metric.E_mpc),
        length=finite_int(metric.length),
    )


def evaluation_row(metric: EpisodeMetric, traced: set[int]) -> EvaluationRow | None:
    if metric.eval_return is None and metric.eval_cost is None:
        return None
    return EvaluationRow(
        episode=metric.episode,
        env_step=metric.env_step,
        eval_return=finite_float(metric.eval_return),
        cost=finite_float(metric.eval_cost),
        A_f=finite_float(metric.eval_A_f),
        E_mpc=finite_float(metric.eval_E_mpc),
        mpc_solves=finite_int(metric.eval_mpc_solves),
        mpc_time_s=finite_float(metric.eval_mpc_time_s),
        validation_cost=finite_float(metric.eval_validation_cost),
        has_trace=metric.episode in traced,
    )


def episode_rows(
    session: Session, run: Run, after: int, limit: int
) -> tuple[list[EpisodeRow], list[EvaluationRow], int]:
    """New episode and evaluation rows after ``after`` and the last episode index returned."""
    metrics = queries.list_episodes(session, run.id, after_episode=after, limit=limit)
    traced = set(queries.list_trace_episodes(session, run.id)) if metrics else set()
    episodes = [row for row in (episode_row(m) for m in metrics) if row is not None]
    rows = [row for row in (evaluation_row(m, traced) for m in metrics) if row is not None]
    last = metrics[-1].episode if metrics else after
    return episodes, rows, last


EPISODE_CSV_COLUMNS: tuple[str, ...] = (
    "episode", "env_step", "train_return", "A_f", "E_mpc", "length", "eval_return", "cost",
    "eval_A_f", "eval_E_mpc", "mpc_solves", "mpc_time_s", "eval_validation_cost",
)  # fmt: skip


def episode_csv_row(m: EpisodeMetric) -> list[Any]:
    return [
        m.episode, m.env_step, m.train_return, m.A_f, m.E_mpc, m.length, m.eval_return,
        m.eval_cost, m.eval_A_f, m.eval_E_mpc, m.eval_mpc_solves, m.eval_mpc_time_s,
        m.eval_validation_cost,
    ]  # fmt: skip


EVALUATION_EPISODE_COLUMNS: tuple[str, ...] = (
    "run_id", "attempt", "model", "set", "index", "return", "cost", "A_f", "E_mpc",
    "mpc_solves", "mpc_time_s", "length", "outcome",
)  # fmt: skip


def evaluation_episode_row(e: EvaluationEpisode) -> list[Any]:
    """A CSV row (``EVALUATION_EPISODE_COLUMNS``) of one final-evaluation episode."""
    return [
        e.run_id, e.attempt, e.model, e.set_name, e.start_index, finite_float(e.return_),
        finite_float(e.cost), finite_float(e.A_f), finite_float(e.E_mpc),
        finite_int(e.mpc_solves), finite_float(e.mpc_time_s), finite_int(e.length), e.outcome,
    ]  # fmt: skip


# --- final evaluations and re-evaluations -------------------------------------------------


def reevaluation_checkpoints(session: Session, run: Run, data_dir: Path) -> dict[str, str]:
    """``db.evaluations.reevaluation_checkpoints``, whether the algorithm is learned filled in
    (``ReevaluationRefused`` says why a run has none)."""
    spec = ALGORITHMS.get(run.algorithm)
    return evaluations.reevaluation_checkpoints(
        session, run, data_dir, learned=spec is not None and spec.learned
    )


def evaluation_settings(config: dict[str, Any] | None) -> dict[str, Any]:
    """The config's evaluation settings (``worker.config.EVALUATION_SETTING_KEYS``), with the
    defaults a config stored before a setting existed stands for."""
    config = config or {}
    with contextlib.suppress(ValueError):  # a config of an older schema: what it has
        config = RunConfig.model_validate(config).model_dump(mode="json")
    return {key: config[key] for key in EVALUATION_SETTING_KEYS if key in config}


def flatten(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested objects as dotted keys (``hyperparameters.learning_rate``), in their order; lists
    and empty objects are values."""
    flat: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, dict) and value:
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _evaluation_entry(run: Run, source_settings: dict[str, Any] | None) -> EvaluationEntry:
    evaluation = json_object(run.evaluation)
    settings = evaluation_settings(json_object(run.config))
    changed: dict[str, Any] = {}
    if source_settings is not None:
        before = flatten(source_settings)
        changed = {k: v for k, v in flatten(settings).items() if k not in before or before[k] != v}
    return EvaluationEntry(
        run_id=run.id,
        name=run.name or "",
        status=run.status,
        error=run.error,
        created_at=run.created_at,
        finished_at=run.finished_at,
        action_selection=action_selection_of(evaluation),
        settings=settings,
        changed=changed,
        summary=summary_of(run),
        evaluation=evaluation,
    )


def evaluations_of(session: Session, run: Run, data_dir: Path) -> EvaluationsOut:
    """The run's own final evaluation and its re-evaluation runs (oldest first)."""
    reason = None
    try:
        reevaluation_checkpoints(session, run, data_dir)
    except ReevaluationRefused as refused:
        reason = str(refused)
    own_settings = evaluation_settings(json_object(run.config))
    return EvaluationsOut(
        run_id=run.id,
        reevaluable=reason is None,
        reason=reason,
        own=_evaluation_entry(run, None),
        reevaluations=[
            _evaluation_entry(other, own_settings)
            for other in queries.list_reevaluations(session, run.id)
        ],
    )


# --- sweeps ------------------------------------------------------------------------------


def sweep_out(session: Session, sweep: Sweep) -> SweepOut:
    return SweepOut(
        id=sweep.id,
        name=sweep.name,
        uuid=sweep.uuid,
        created_at=sweep.created_at,
        grid=json_object(sweep.grid) or {},
        run_ids=queries.sweep_run_ids(session, sweep.id),
        status_counts=queries.status_counts(session, sweep_id=sweep.id),
    )
