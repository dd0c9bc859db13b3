"""Queries behind the routers and the conversion of rows into response bodies.

Writes go through ``db.queue`` (its functions own the transactions); this module only reads.
Every number read from the database passes ``finite_float`` so no stored value can break a
response.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from fastapi import HTTPException
from sqlalchemy import Select, func, select
from sqlalchemy.orm import Session, defer

from backend.schemas import (
    CompareCell,
    CompareMatrix,
    CompareOut,
    CompareRun,
    EpisodeRow,
    EvaluationEntry,
    EvaluationRow,
    EvaluationsOut,
    OutcomeSums,
    RunOut,
    Summary,
    SweepOut,
    finite_float,
)
from backend.trace_cache import TraceCache
from db import evaluations
from db.models import SUMMARY_COLUMNS, EpisodeMetric, Run, RunStatus, Sweep, Trace
from db.queries import has_tag, list_evaluation_episodes
from db.traces import decode_trace
from worker.config import EVALUATION_SETTING_KEYS, RunConfig, method_label
from worker.hyperparams import ALGORITHM_NAMES, ALGORITHMS

SUMMARY_KEYS: tuple[str, ...] = tuple(SUMMARY_COLUMNS)
OUTCOME_KEYS: tuple[str, ...] = ("outcome_ok", "outcome_off_path", "outcome_left_band")
# Sort keys of GET /api/runs -> column; summary keys sort on their columns.
SORT_COLUMNS: dict[str, Any] = {
    "id": Run.id,
    "created_at": Run.created_at,
    "started_at": Run.started_at,
    "finished_at": Run.finished_at,
    "name": func.lower(Run.name),  # people expect "alpha" before "Beta"
    "algorithm": Run.algorithm,
    "status": Run.status,
    "progress": Run.progress,
    "rho_c": Run.rho_c,
    "seed": Run.seed,
    **SUMMARY_COLUMNS,
}
RUN_STATUSES: tuple[str, ...] = tuple(status.value for status in RunStatus)


def field_error(field_name: str, message: str, source: str = "query") -> HTTPException:
    """A 422 in the same shape as request validation errors."""
    return HTTPException(
        status_code=422,
        detail=[
            {
                "field": field_name,
                "loc": [source, *field_name.split(".")],
                "msg": message,
                "type": "value_error",
            }
        ],
    )


def _finite_int(value: Any) -> int | None:
    return (
        int(value) if isinstance(value, int | np.integer) and not isinstance(value, bool) else None
    )


def _json_object(value: Any) -> dict[str, Any] | None:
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


def run_out(run: Run) -> RunOut:
    tags = run.tags if isinstance(run.tags, list) else []
    evaluation = _json_object(run.evaluation)
    return RunOut(
        id=run.id,
        name=run.name or "",
        algorithm=run.algorithm,
        status=run.status,
        progress=finite_float(run.progress) or 0.0,
        cancel_requested=bool(run.cancel_requested),
        rho_c=finite_float(run.rho_c) or 0.0,
        seed=run.seed,
        config=_json_object(run.config) or {},
        summary=summary_of(run),
        action_selection=action_selection_of(evaluation),
        evaluation=evaluation,
        error=run.error,
        tags=[str(tag) for tag in tags],
        sweep_id=run.sweep_id,
        source_run_id=run.source_run_id,
        created_at=run.created_at,
        started_at=run.started_at,
        finished_at=run.finished_at,
        attempt=run.attempt,
        environment=_json_object(run.environment),
    )


def get_run(session: Session, run_id: int) -> Run:
    run = session.get(Run, run_id, options=[defer(Run.log)])
    if run is None:
        raise HTTPException(404, f"run {run_id} not found")
    return run


@dataclass
class RunFilters:
    statuses: list[str] = field(default_factory=list)
    algorithms: list[str] = field(default_factory=list)
    sweep_id: int | None = None
    tag: str | None = None
    rho_c: float | None = None
    text: str | None = None

    def is_empty(self) -> bool:
        return not (
            self.statuses or self.algorithms or self.tag or self.text
            or self.sweep_id is not None or self.rho_c is not None
        )  # fmt: skip

    def apply(self, query: Select[Any], dialect: str = "sqlite") -> Select[Any]:
        if self.statuses:
            query = query.where(Run.status.in_(self.statuses))
        if self.algorithms:
            query = query.where(Run.algorithm.in_(self.algorithms))
        if self.sweep_id is not None:
            query = query.where(Run.sweep_id == self.sweep_id)
        if self.tag:
            query = query.where(has_tag(self.tag))
        if self.rho_c is not None:
            query = query.where(Run.rho_c == self.rho_c)
        if self.text:
            query = query.where(_name_contains(self.text, dialect))
        return query


def _name_contains(text: str, dialect: str) -> Any:
    """Case-insensitive substring match, with LIKE wildcards in ``text`` taken literally.

    SQLite's LIKE already ignores ASCII case (``icontains`` would add lower() on both sides);
    PostgreSQL gets ILIKE.
    """
    escaped = text.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    pattern = f"%{escaped}%"
    if dialect == "sqlite":
        return Run.name.like(pattern, escape="\\")
    return Run.name.ilike(pattern, escape="\\")


def split_list(values: Sequence[str] | None, allowed: Sequence[str], field_name: str) -> list[str]:
    """Repeated and comma-separated query values, each checked against ``allowed``."""
    result: list[str] = []
    for value in values or []:
        for part in value.split(","):
            part = part.strip()
            if not part:
                continue
            if part not in allowed:
                raise field_error(
                    field_name, f"unknown value {part!r}; allowed: {', '.join(allowed)}"
                )
            result.append(part)
    return result


def order_clause(sort: str) -> list[Any]:
    descending = sort.startswith("-")
    column = SORT_COLUMNS[sort.lstrip("-")]
    primary = column.desc() if descending else column.asc()
    tie_break = Run.id.desc() if descending else Run.id.asc()
    return [primary.nulls_last(), tie_break]


def list_runs(
    session: Session, filters: RunFilters, sort: str, limit: int, offset: int
) -> tuple[list[Run], int]:
    """One page of runs and the number of all matches.

    The page's ids are found first and the rows loaded after: sorting (id, sort key) pairs is
    far cheaper than sorting whole rows with their JSON configs (3-4x on 10,000 runs). With
    filters, the count rides along as a window function, so the matches are scanned once.
    """
    dialect = session.get_bind().dialect.name
    ordered = filters.apply(select(Run.id), dialect).order_by(*order_clause(sort))
    if filters.is_empty():
        total = session.execute(select(func.count()).select_from(Run)).scalar_one()
        page_ids = list(session.scalars(ordered.limit(limit).offset(offset)))
    else:
        page = session.execute(
            ordered.add_columns(func.count().over()).limit(limit).offset(offset)
        ).all()
        page_ids = [row[0] for row in page]
        if page:
            total = page[0][1]
        else:  # past the end: the window saw no row to report the count on
            total = session.execute(
                filters.apply(select(func.count()).select_from(Run), dialect)
            ).scalar_one()
    rows = {
        run.id: run
        for run in session.scalars(select(Run).options(defer(Run.log)).where(Run.id.in_(page_ids)))
    }
    return [rows[run_id] for run_id in page_ids if run_id in rows], int(total)


# --- episodes and traces -----------------------------------------------------------------


def episode_metrics(session: Session, run: Run, after: int, limit: int) -> list[EpisodeMetric]:
    return list(
        session.scalars(
            select(EpisodeMetric)
            .where(
                EpisodeMetric.run_id == run.id,
                EpisodeMetric.attempt == run.attempt,
                EpisodeMetric.episode > after,
            )
            .order_by(EpisodeMetric.episode)
            .limit(limit)
        ).all()
    )


def traced_episodes(session: Session, run: Run) -> set[int]:
    return set(
        session.scalars(
            select(Trace.episode).where(Trace.run_id == run.id, Trace.attempt == run.attempt)
        ).all()
    )


def episode_row(metric: EpisodeMetric) -> EpisodeRow | None:
    if metric.train_return is None and metric.length is None:
        return None  # an evaluation stored without its training episode
    return EpisodeRow(
        episode=metric.episode,
        env_step=metric.env_step,
        train_return=finite_float(metric.train_return),
        A_f=finite_float(metric.A_f),
        E_mpc=finite_float(metric.E_mpc),
        length=_finite_int(metric.length),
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
        mpc_solves=_finite_int(metric.eval_mpc_solves),
        mpc_time_s=finite_float(metric.eval_mpc_time_s),
        validation_cost=finite_float(metric.eval_validation_cost),
        has_trace=metric.episode in traced,
    )


def episode_rows(
    session: Session, run: Run, after: int, limit: int
) -> tuple[list[EpisodeRow], list[EvaluationRow], int]:
    """New episode and evaluation rows after ``after`` and the last episode index returned."""
    metrics = episode_metrics(session, run, after, limit)
    traced = traced_episodes(session, run) if metrics else set()
    episodes = [row for row in (episode_row(m) for m in metrics) if row is not None]
    evaluations = [row for row in (evaluation_row(m, traced) for m in metrics) if row is not None]
    last = metrics[-1].episode if metrics else after
    return episodes, evaluations, last


def load_trace(
    session: Session, run: Run, episode: int | None, cache: TraceCache | None = None
) -> tuple[int, dict[str, np.ndarray]]:
    """The trace of ``episode`` (None: the newest traced episode) of the run's current attempt."""
    query = select(Trace.id, Trace.episode, Trace.fields).where(
        Trace.run_id == run.id, Trace.attempt == run.attempt
    )
    if episode is None:
        query = query.order_by(Trace.episode.desc()).limit(1)
    else:
        query = query.where(Trace.episode == episode)
    found = session.execute(query).first()
    if found is None:
        which = "any episode" if episode is None else f"episode {episode}"
        raise HTTPException(404, f"run {run.id} has no trace for {which}")

    def decode() -> dict[str, np.ndarray]:
        data = session.execute(select(Trace.data).where(Trace.id == found.id)).scalar_one()
        return decode_trace(data, list(found.fields))

    if cache is None:
        return found.episode, decode()
    key = (run.id, run.created_at, run.attempt, found.episode)
    return found.episode, cache.get_or_load(key, decode)


# --- comparison --------------------------------------------------------------------------


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    mean = math.fsum(values) / len(values)
    variance = math.fsum((v - mean) ** 2 for v in values) / len(values)
    return mean, math.sqrt(variance)


def compare_runs(session: Session, run_ids: Sequence[int]) -> CompareOut:
    runs = {
        run.id: run
        for run in session.scalars(select(Run).options(defer(Run.log)).where(Run.id.in_(run_ids)))
    }
    missing = [run_id for run_id in run_ids if run_id not in runs]
    if missing:
        raise HTTPException(404, f"runs not found: {', '.join(map(str, missing))}")
    ordered = [runs[run_id] for run_id in run_ids]
    rows = [
        CompareRun(
            id=run.id,
            name=run.name or "",
            algorithm=run.algorithm,
            method=method_label(run.algorithm, run.config),
            rho_c=finite_float(run.rho_c) or 0.0,
            seed=run.seed,
            status=run.status,
            summary=summary_of(run),
        )
        for run in ordered
    ]
    # One cell per method (not algorithm): periodic k2 and k5, or ddqn with and without the
    # steps-since-event observation, are different arms and are never averaged together.
    groups: dict[tuple[str, str, float], list[CompareRun]] = {}
    for row in rows:
        if row.status == RunStatus.SUCCEEDED.value and row.summary.cost is not None:
            groups.setdefault((row.algorithm, row.method, row.rho_c), []).append(row)
    cells = []
    for (algorithm, method, rho_c), members in groups.items():
        means: dict[str, float | None] = {}
        stds: dict[str, float | None] = {}
        for key in SUMMARY_KEYS:
            values = [
                v
                for v in (
                    getattr(m.summary, "return_" if key == "return" else key) for m in members
                )
                if v is not None
            ]
            means[key], stds[key] = _mean_std(values)
        sums: dict[str, float | None] = {}
        for key in OUTCOME_KEYS:
            counts = [v for v in (getattr(m.summary, key) for m in members) if v is not None]
            sums[key] = math.fsum(counts) if counts else None
        cells.append(
            CompareCell(
                algorithm=algorithm,
                method=method,
                rho_c=rho_c,
                n=len(members),
                run_ids=[m.id for m in members],
                mean=Summary.model_validate(means),
                std=Summary.model_validate(stds),
                sum=OutcomeSums.model_validate(sums),
            )
        )
    order = {name: index for index, name in enumerate(ALGORITHM_NAMES)}
    cells.sort(key=lambda c: (order.get(c.algorithm, len(order)), c.algorithm, c.method, c.rho_c))
    algorithms = sorted({c.algorithm for c in cells}, key=lambda a: (order.get(a, len(order)), a))
    methods = list(dict.fromkeys(c.method for c in cells))  # in the cells' order
    return CompareOut(
        runs=rows,
        matrix=CompareMatrix(
            algorithms=algorithms,
            methods=methods,
            rho_c=sorted({c.rho_c for c in cells}),
            cells=cells,
        ),
    )


# --- final evaluations and re-evaluations -------------------------------------------------

EVALUATION_EPISODE_COLUMNS: tuple[str, ...] = (
    "run_id",
    "attempt",
    "model",
    "set",
    "index",
    "return",
    "cost",
    "A_f",
    "E_mpc",
    "mpc_solves",
    "mpc_time_s",
    "length",
    "outcome",
)


def evaluation_episode_rows(session: Session, run_ids: Sequence[int]) -> list[list[Any]]:
    """CSV rows (``EVALUATION_EPISODE_COLUMNS``) of the runs' current-attempt final evaluations."""
    return [
        [
            e.run_id,
            e.attempt,
            e.model,
            e.set_name,
            e.start_index,
            finite_float(e.return_),
            finite_float(e.cost),
            finite_float(e.A_f),
            finite_float(e.E_mpc),
            _finite_int(e.mpc_solves),
            finite_float(e.mpc_time_s),
            _finite_int(e.length),
            e.outcome,
        ]
        for e in list_evaluation_episodes(session, list(run_ids))
    ]


def existing_run_ids(session: Session, run_ids: Sequence[int]) -> list[int]:
    """``run_ids`` in the order given; 404 naming the unknown ones."""
    found = set(session.scalars(select(Run.id).where(Run.id.in_(list(run_ids)))))
    missing = [run_id for run_id in run_ids if run_id not in found]
    if missing:
        raise HTTPException(404, f"runs not found: {', '.join(map(str, missing))}")
    return list(run_ids)


def sweep_run_ids(session: Session, sweep_id: int) -> list[int]:
    get_sweep(session, sweep_id)  # 404 for an unknown sweep
    return list(session.scalars(select(Run.id).where(Run.sweep_id == sweep_id).order_by(Run.id)))


def reevaluation_checkpoints(session: Session, run: Run, data_dir: Path) -> dict[str, str]:
    """``db.evaluations.reevaluation_checkpoints`` with a 409 saying why a run has none."""
    spec = ALGORITHMS.get(run.algorithm)
    try:
        return evaluations.reevaluation_checkpoints(
            session, run, data_dir, learned=spec is not None and spec.learned
        )
    except evaluations.ReevaluationRefused as refused:
        raise HTTPException(409, str(refused)) from None


def evaluation_settings(config: dict[str, Any] | None) -> dict[str, Any]:
    """The config's evaluation settings (``worker.config.EVALUATION_SETTING_KEYS``), with the
    defaults a config stored before a setting existed stands for."""
    config = config or {}
    with contextlib.suppress(ValueError):  # a config of an older schema: what it has
        config = RunConfig.model_validate(config).model_dump(mode="json")
    return {key: config[key] for key in EVALUATION_SETTING_KEYS if key in config}


def _flatten(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, dict) and value:
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _evaluation_entry(run: Run, source_settings: dict[str, Any] | None) -> EvaluationEntry:
    evaluation = _json_object(run.evaluation)
    settings = evaluation_settings(_json_object(run.config))
    changed: dict[str, Any] = {}
    if source_settings is not None:
        before = _flatten(source_settings)
        changed = {k: v for k, v in _flatten(settings).items() if k not in before or before[k] != v}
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
    except HTTPException as refused:
        reason = str(refused.detail)
    own_settings = evaluation_settings(_json_object(run.config))
    reevaluations = session.scalars(
        select(Run).options(defer(Run.log)).where(Run.source_run_id == run.id).order_by(Run.id)
    ).all()
    return EvaluationsOut(
        run_id=run.id,
        reevaluable=reason is None,
        reason=reason,
        own=_evaluation_entry(run, None),
        reevaluations=[_evaluation_entry(other, own_settings) for other in reevaluations],
    )


# --- sweeps ------------------------------------------------------------------------------


def sweep_out(session: Session, sweep: Sweep) -> SweepOut:
    members = session.execute(
        select(Run.id, Run.status).where(Run.sweep_id == sweep.id).order_by(Run.id)
    ).all()
    counts = dict.fromkeys(RUN_STATUSES, 0)
    for member in members:
        counts[member.status] = counts.get(member.status, 0) + 1
    return SweepOut(
        id=sweep.id,
        name=sweep.name,
        created_at=sweep.created_at,
        grid=_json_object(sweep.grid) or {},
        run_ids=[member.id for member in members],
        status_counts=counts,
    )


def get_sweep(session: Session, sweep_id: int) -> Sweep:
    sweep = session.get(Sweep, sweep_id)
    if sweep is None:
        raise HTTPException(404, f"sweep {sweep_id} not found")
    return sweep


def list_sweeps(session: Session, limit: int, offset: int) -> tuple[list[SweepOut], int]:
    total = session.execute(select(func.count()).select_from(Sweep)).scalar_one()
    sweeps = session.scalars(
        select(Sweep).order_by(Sweep.id.desc()).limit(limit).offset(offset)
    ).all()
    return [sweep_out(session, sweep) for sweep in sweeps], int(total)
