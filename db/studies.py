"""Hyperparameter studies: Optuna's ask-and-tell on an RDB storage, trials as ordinary runs.

A study row (``db.models.Study``) says what to search; each Optuna trial is a ``StudyTrial``
row and ``seeds_per_trial`` queued runs (``StudyTrialRun`` links them; the runs are tagged
``study:<id>`` and ``study:<id>/trial:<n>``). Whoever changes a study does it through these
functions, each one transaction that first takes the studies lock (SQLite: the write lock of
``BEGIN IMMEDIATE``; PostgreSQL: a transaction-level advisory lock), so concurrent workers and
the API never ask the same trial twice or tell one twice:

- ``create_study`` stores the study, creates its Optuna study and asks the first
  ``parallel_trials`` trials (their runs queued at once);
- ``advance_study`` tells Optuna the trials whose runs have all finished (COMPLETE with the mean
  objective, PRUNED, or FAIL) and asks new ones until ``n_trials`` were asked; the worker calls
  it after each run of a study ends and, for anything missed (a run cancelled from the API, a
  worker that died between the run's end and the tell), from its periodic sweep
  (``advance_due_studies``);
- ``report_intermediate`` stores a periodic evaluation's value (the mean over the trial's seeds
  at that step) and asks the pruner; ``True`` tells the worker to stop the run (pruned);
- ``stop_study`` asks no more trials and cancels the unfinished runs.

Optuna's tables do not live in our schema: its Alembic version table has the same name as ours.
On SQLite they are in a file beside the database (``empc.sqlite3`` -> ``empc-optuna.sqlite3``),
on PostgreSQL in the schema ``optuna`` of the same database (``optuna_storage_url``). The
trials' parameters, states, values and intermediate values are mirrored in our tables, so
reading a study never opens Optuna's storage. Nothing here speaks HTTP; no worker or backend
import: the caller passes ``make_config`` (``worker.config.study.trial_config``), which turns a
trial's parameters into a validated run config.
"""

from __future__ import annotations

import json
import logging
import math
import sqlite3
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sqlalchemy import Engine, event, func, select, text
from sqlalchemy.engine import URL, make_url
from sqlalchemy.orm import Session

from db import queue
from db.engine import normalize_url, read_session, write_session
from db.errors import Conflict, NotFound
from db.models import (
    Run,
    RunStatus,
    Study,
    StudyStatus,
    StudyTrial,
    StudyTrialRun,
    TrialState,
    new_uuid,
    utc_now,
)

if TYPE_CHECKING:
    import optuna

log = logging.getLogger("empc.studies")

# Arbitrary constant key of the PostgreSQL advisory lock that serialises study changes.
STUDY_LOCK_KEY = 724_310_915
OPTUNA_SCHEMA = "optuna"
PRUNED_TAG = "pruned"
MIN_TRIALS_FOR_IMPORTANCE = 3
MakeConfig = Callable[[Mapping[str, Any], Mapping[str, Any], int], dict[str, Any]]

ACTIVE_RUN_STATUSES = frozenset({RunStatus.QUEUED.value, RunStatus.RUNNING.value})


class StudyNotFound(NotFound):
    def __init__(self, study_id: int) -> None:
        super().__init__(f"study {study_id} not found")
        self.study_id = study_id


class StudyUnsupported(Conflict):
    """The database cannot hold a study (an in-memory SQLite database has no file beside it)."""


def study_tag(study_id: int) -> str:
    return f"study:{study_id}"


def trial_tag(study_id: int, number: int) -> str:
    return f"study:{study_id}/trial:{number}"


# --- Optuna's storage ------------------------------------------------------------------------


def _optuna() -> Any:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def optuna_storage_url(url: str | URL) -> tuple[str, dict[str, Any]]:
    """(URL, engine kwargs) of the Optuna storage that goes with our database ``url``.

    SQLite: a file beside ours (``<stem>-optuna<suffix>``); PostgreSQL: the same database, the
    ``optuna`` schema first on the search path.
    """
    parsed = normalize_url(url)
    if parsed.get_backend_name() == "sqlite":
        if parsed.database in (None, "", ":memory:"):
            raise StudyUnsupported(
                "studies need a database file (an in-memory SQLite database has none)"
            )
        path = Path(parsed.database).expanduser()
        beside = path.with_name(f"{path.stem}-optuna{path.suffix or '.sqlite3'}")
        return f"sqlite:///{beside}", {"connect_args": {"timeout": 30}}
    return parsed.render_as_string(hide_password=False), {
        "connect_args": {"options": f"-csearch_path={OPTUNA_SCHEMA}"},
        "pool_pre_ping": True,
    }


_storages: dict[str, Any] = {}
_storages_lock = threading.Lock()


def _storage(engine: Engine) -> Any:
    """This process's Optuna RDB storage for ``engine``'s database (created on first use, under
    the studies lock, so concurrent processes never race to create its tables)."""
    url, kwargs = optuna_storage_url(engine.url)
    with _storages_lock:
        storage = _storages.get(url)
        if storage is None:
            if engine.dialect.name == "postgresql":
                with engine.begin() as connection:
                    connection.execute(text(f"CREATE SCHEMA IF NOT EXISTS {OPTUNA_SCHEMA}"))
            if engine.dialect.name == "sqlite":
                _sqlite_wal(url)
            storage = _optuna().storages.RDBStorage(url, engine_kwargs=kwargs)
            if engine.dialect.name == "sqlite":
                # As our own file: WAL and synchronous=NORMAL (each Optuna write is a commit;
                # with the default full sync an ask of 10 parameters takes a quarter second).
                event.listen(storage.engine, "connect", _sqlite_pragmas)
                storage.engine.dispose()  # the pooled connections predate the listener
            _storages[url] = storage
        return storage


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA synchronous=NORMAL")
    cursor.execute("PRAGMA busy_timeout=30000")
    cursor.close()


def _sqlite_wal(url: str) -> None:
    """Put Optuna's SQLite file in WAL mode (persistent; creates the file)."""
    path = make_url(url).database
    assert path is not None
    connection = sqlite3.connect(path, timeout=30)
    try:
        connection.execute("PRAGMA journal_mode=WAL")
    finally:
        connection.close()


def dispose_storages() -> None:
    """Close this process's Optuna connections (tests, shutdown)."""
    with _storages_lock:
        for storage in _storages.values():
            storage.engine.dispose()
        _storages.clear()


def _lock(session: Session) -> None:
    """The studies lock, held until the transaction ends (SQLite: BEGIN IMMEDIATE holds it)."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": STUDY_LOCK_KEY})


def distributions(search_space: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The Optuna distributions of a stored search space."""
    optuna = _optuna()
    found: dict[str, Any] = {}
    for parameter in search_space:
        name, kind = parameter["name"], parameter["type"]
        if kind == "float":
            found[name] = optuna.distributions.FloatDistribution(
                parameter["low"], parameter["high"], log=parameter["log"]
            )
        elif kind == "int":
            found[name] = optuna.distributions.IntDistribution(
                parameter["low"], parameter["high"], log=parameter["log"]
            )
        else:
            found[name] = optuna.distributions.CategoricalDistribution(parameter["choices"])
    return found


def _sampler(row: Study) -> Any:
    optuna = _optuna()
    # A sampler is built for each ask, possibly in another process: seeded by the ask count, so
    # a seeded study is reproducible and no two asks repeat the same draws.
    seed = None if row.sampler_seed is None else row.sampler_seed + row.trials_asked
    if row.sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed)


def _pruner(row: Study) -> Any:
    optuna = _optuna()
    if row.pruner == "none":
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(
        n_startup_trials=row.pruner_startup_trials, n_warmup_steps=row.pruner_warmup_steps
    )


def _load(storage: Any, row: Study) -> optuna.Study:
    study: optuna.Study = _optuna().load_study(
        study_name=row.optuna_study_name,
        storage=storage,
        sampler=_sampler(row),
        pruner=_pruner(row),
    )
    return study


# --- creating and advancing ------------------------------------------------------------------

STUDY_FIELDS = (
    "name",
    "algorithm",
    "rho_c",
    "overrides",
    "base_config",
    "search_space",
    "objective",
    "n_trials",
    "parallel_trials",
    "seeds_per_trial",
    "sampler",
    "sampler_seed",
    "pruner",
    "pruner_startup_trials",
    "pruner_warmup_steps",
    "tags",
)


def create_study(engine: Engine, plan: Mapping[str, Any], make_config: MakeConfig) -> int:
    """Store a validated study plan (``worker.config.study.StudyPlan.as_dict()``), create its
    Optuna study and queue its first trials; returns the study id."""
    values = {key: plan[key] for key in STUDY_FIELDS}
    values["tags"] = queue.check_tags(values["tags"])
    try:
        json.dumps(values, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise ValueError(f"study: not storable as strict JSON ({error})") from None
    with write_session(engine) as session:
        _lock(session)
        storage = _storage(engine)
        uuid = new_uuid()
        row = Study(
            uuid=uuid,
            optuna_study_name=f"empc-study-{uuid}",
            status=StudyStatus.RUNNING.value,
            trials_asked=0,
            **values,
        )
        session.add(row)
        session.flush()
        _optuna().create_study(
            storage=storage, study_name=row.optuna_study_name, direction="minimize"
        )
        _fill(session, storage, row, make_config)
        return row.id


def _fill(session: Session, storage: Any, row: Study, make_config: MakeConfig) -> int:
    """Ask trials and queue their runs while the study may have more in flight; how many."""
    running = session.scalar(
        select(func.count())
        .select_from(StudyTrial)
        .where(StudyTrial.study_id == row.id, StudyTrial.state == TrialState.RUNNING.value)
    )
    active = int(running or 0)
    asked = 0
    space = distributions(row.search_space)
    optuna_study_id = None
    while (
        row.status == StudyStatus.RUNNING.value
        and row.trials_asked < row.n_trials
        and active < row.parallel_trials
    ):
        study = _load(storage, row)  # a sampler seeded for this ask
        trial = study.ask(space)
        if optuna_study_id is None:
            optuna_study_id = storage.get_study_id_from_name(row.optuna_study_name)
        trial_id = storage.get_trial_id_from_study_id_trial_number(optuna_study_id, trial.number)
        params = dict(trial.params)
        row.trials_asked += 1
        asked += 1
        seed = int(row.base_config.get("seed", 0))
        try:
            # Validated once (and for the last seed, whose number may be out of range); the
            # other seeds' configs differ only in their seed.
            first = make_config(row.base_config, params, seed)
            if row.seeds_per_trial > 1:
                make_config(row.base_config, params, seed + row.seeds_per_trial - 1)
            configs = [{**first, "seed": seed + i} for i in range(row.seeds_per_trial)]
        except ValueError as error:
            study.tell(trial.number, state=_optuna().trial.TrialState.FAIL)
            session.add(
                StudyTrial(
                    study_id=row.id,
                    number=trial.number,
                    optuna_trial_id=trial_id,
                    params=params,
                    state=TrialState.FAILED.value,
                    intermediate={},
                    error=f"the sampled configuration was refused: {error}",
                    finished_at=utc_now(),
                )
            )
            continue
        trial_row = StudyTrial(
            study_id=row.id,
            number=trial.number,
            optuna_trial_id=trial_id,
            params=params,
            state=TrialState.RUNNING.value,
            intermediate={},
        )
        session.add(trial_row)
        session.flush()
        tags = [*row.tags, study_tag(row.id), trial_tag(row.id, trial.number)]
        runs = [
            queue.new_run(
                config,
                name=f"{row.name}: trial {trial.number} seed {config['seed']}"[:200],
                tags=tags,
            )
            for config in configs
        ]
        session.add_all(runs)
        session.flush()
        session.add_all(
            StudyTrialRun(trial_id=trial_row.id, run_id=run.id, seed_index=index, intermediate={})
            for index, run in enumerate(runs)
        )
        active += 1
    session.flush()
    return asked


@dataclass
class _Told:
    state: TrialState
    value: float | None = None
    error: str | None = None


def _objective(run: Run, objective: str) -> float | None:
    value = run.validation_cost if objective == "validation_cost" else run.cost
    return None if value is None or not math.isfinite(value) else float(value)


def _verdict(row: Study, trial: StudyTrial, runs: dict[int, Run]) -> _Told | None:
    """How a running trial ends now, or None while a run of it is still queued or running."""
    statuses = []
    for link in trial.runs:
        run = runs.get(link.run_id) if link.run_id is not None else None
        statuses.append(run.status if run is not None else None)
    if any(status in ACTIVE_RUN_STATUSES for status in statuses):
        return None
    if trial.pruned_step is not None:
        last = trial.intermediate.get(str(trial.pruned_step))
        return _Told(TrialState.PRUNED, last)
    values: list[float] = []
    problems: list[str] = []
    for link in trial.runs:
        run = runs.get(link.run_id) if link.run_id is not None else None
        if run is None:
            problems.append(f"seed {link.seed_index}: its run was deleted")
        elif run.status != RunStatus.SUCCEEDED.value:
            reason = (run.error or "").strip().splitlines()
            problems.append(f"run {run.id} {run.status}" + (f": {reason[0]}" if reason else ""))
        elif (value := _objective(run, row.objective)) is None:
            problems.append(f"run {run.id} has no {row.objective}")
        else:
            values.append(value)
    if problems:
        return _Told(TrialState.FAILED, error="; ".join(problems)[:2000])
    return _Told(TrialState.COMPLETE, sum(values) / len(values))


def _reconcile(session: Session, storage: Any, row: Study) -> bool:
    """Tell Optuna every running trial whose runs have all finished; True when one was told."""
    optuna = _optuna()
    trials = session.scalars(
        select(StudyTrial).where(
            StudyTrial.study_id == row.id, StudyTrial.state == TrialState.RUNNING.value
        )
    ).all()
    run_ids = [link.run_id for trial in trials for link in trial.runs if link.run_id is not None]
    runs = {run.id: run for run in session.scalars(select(Run).where(Run.id.in_(run_ids))).all()}
    study = None
    told = False
    for trial in trials:
        verdict = _verdict(row, trial, runs)
        if verdict is None:
            continue
        study = study or _load(storage, row)
        if verdict.state == TrialState.COMPLETE:
            study.tell(trial.number, verdict.value, skip_if_finished=True)
        elif verdict.state == TrialState.PRUNED:
            study.tell(trial.number, state=optuna.trial.TrialState.PRUNED, skip_if_finished=True)
            for link in trial.runs:
                run = runs.get(link.run_id) if link.run_id is not None else None
                if run is not None and run.status == RunStatus.SUCCEEDED.value:
                    run.tags = queue.check_tags([*run.tags, PRUNED_TAG])
        else:
            study.tell(trial.number, state=optuna.trial.TrialState.FAIL, skip_if_finished=True)
        trial.state = verdict.state.value
        trial.value = verdict.value
        trial.error = verdict.error
        trial.finished_at = utc_now()
        told = True
    # A trial asked by a transaction that did not commit: Optuna has it, we do not.
    study = study or _load(storage, row)
    known = set(session.scalars(select(StudyTrial.number).where(StudyTrial.study_id == row.id)))
    for orphan in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        if orphan.number not in known:
            study.tell(orphan.number, state=optuna.trial.TrialState.FAIL, skip_if_finished=True)
    if told:
        row.importances = _importances(study)
    return told


def _importances(study: optuna.Study) -> dict[str, float] | None:
    """Optuna's parameter importances (PED-ANOVA) once enough trials completed, else None."""
    optuna = _optuna()
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if len(complete) < MIN_TRIALS_FOR_IMPORTANCE:
        return None
    try:
        found = optuna.importance.get_param_importances(study)
    except Exception as error:  # too few distinct values, a single parameter value, ...
        log.info("study %s: no parameter importances yet (%s)", study.study_name, error)
        return None
    importances = {str(k): float(v) for k, v in found.items() if math.isfinite(float(v))}
    return importances or None


def _finish_if_done(session: Session, row: Study) -> None:
    running = session.scalar(
        select(func.count())
        .select_from(StudyTrial)
        .where(StudyTrial.study_id == row.id, StudyTrial.state == TrialState.RUNNING.value)
    )
    if running:
        return
    if row.status == StudyStatus.RUNNING.value and row.trials_asked >= row.n_trials:
        row.status = StudyStatus.COMPLETED.value
    if row.status != StudyStatus.RUNNING.value and row.finished_at is None:
        row.finished_at = utc_now()


def advance_study(engine: Engine, study_id: int, make_config: MakeConfig | None) -> None:
    """Tell the finished trials, ask new ones (with ``make_config``; None: ask nothing), and end
    the study once every trial was asked and told. Safe to call any time, from any process."""
    with write_session(engine) as session:
        _lock(session)
        row = session.get(Study, study_id)
        if row is None:
            raise StudyNotFound(study_id)
        if row.status == StudyStatus.COMPLETED.value or (
            row.status == StudyStatus.STOPPED.value and row.finished_at is not None
        ):
            return
        storage = _storage(engine)
        _reconcile(session, storage, row)
        if make_config is not None:
            _fill(session, storage, row, make_config)
        _finish_if_done(session, row)


def _needs_attention(session: Session, row: Study) -> bool:
    """Cheap read-side check: would ``advance_study`` change anything?"""
    running = session.execute(
        select(StudyTrial.id, Run.status)
        .join(StudyTrialRun, StudyTrialRun.trial_id == StudyTrial.id)
        .outerjoin(Run, Run.id == StudyTrialRun.run_id)
        .where(StudyTrial.study_id == row.id, StudyTrial.state == TrialState.RUNNING.value)
    ).all()
    active: dict[int, bool] = {}
    for trial_id, status in running:
        active[trial_id] = active.get(trial_id, False) or status in ACTIVE_RUN_STATUSES
    if any(not busy for busy in active.values()):
        return True  # a trial to tell
    if row.status == StudyStatus.RUNNING.value:
        if row.trials_asked < row.n_trials:
            return len(active) < row.parallel_trials  # room for another trial
        return not active  # every trial told: completed
    return not active and row.finished_at is None  # stopped, its last trial ended


def advance_due_studies(engine: Engine, make_config: MakeConfig) -> list[int]:
    """``advance_study`` every unfinished study that needs it; their ids (the worker's sweep)."""
    with read_session(engine) as session:
        rows = session.scalars(
            select(Study).where(
                (Study.status == StudyStatus.RUNNING.value)
                | ((Study.status == StudyStatus.STOPPED.value) & Study.finished_at.is_(None))
            )
        ).all()
        due = [row.id for row in rows if _needs_attention(session, row)]
    for study_id in due:
        advance_study(engine, study_id, make_config)
    return due


def study_of_run(engine: Engine, run_id: int) -> int | None:
    """The id of the study whose trial ``run_id`` is a run of, or None."""
    with read_session(engine) as session:
        return session.scalar(
            select(StudyTrial.study_id)
            .join(StudyTrialRun, StudyTrialRun.trial_id == StudyTrial.id)
            .where(StudyTrialRun.run_id == run_id)
        )


@dataclass(frozen=True)
class RunStudyInfo:
    """What the worker needs to report a study run's evaluations."""

    study_id: int
    objective: str
    total_steps: int


def run_study_info(engine: Engine, run_id: int) -> RunStudyInfo | None:
    with read_session(engine) as session:
        row = session.execute(
            select(Study.id, Study.objective, Study.base_config)
            .join(StudyTrial, StudyTrial.study_id == Study.id)
            .join(StudyTrialRun, StudyTrialRun.trial_id == StudyTrial.id)
            .where(StudyTrialRun.run_id == run_id)
        ).first()
    if row is None:
        return None
    return RunStudyInfo(row.id, row.objective, int(row.base_config.get("total_steps") or 0))


def report_intermediate(engine: Engine, run_id: int, step: int, value: float) -> bool:
    """Store a periodic evaluation of a study run (``step``: the training episode it followed)
    and ask the pruner; True when the run should stop (its trial is pruned)."""
    if not math.isfinite(value):
        return False
    to_cancel: list[int] = []
    with write_session(engine) as session:
        _lock(session)
        link = session.scalar(select(StudyTrialRun).where(StudyTrialRun.run_id == run_id))
        if link is None:
            return False
        trial = link.trial
        row = trial.study
        if trial.state != TrialState.RUNNING.value:
            return False
        if trial.pruned_step is not None:
            return True  # another seed of the trial was pruned
        key = str(int(step))
        link.intermediate = {**link.intermediate, key: float(value)}
        reported = [other.intermediate[key] for other in trial.runs if key in other.intermediate]
        mean = sum(reported) / len(reported)
        trial.intermediate = {**trial.intermediate, key: mean}
        storage = _storage(engine)
        storage.set_trial_intermediate_value(trial.optuna_trial_id, int(step), mean)
        if row.pruner == "none":
            return False
        study = _load(storage, row)
        if not study.pruner.prune(study, storage.get_trial(trial.optuna_trial_id)):
            return False
        trial.pruned_step = int(step)
        run_ids = [other.run_id for other in trial.runs if other.run_id is not None]
        to_cancel = list(
            session.scalars(
                select(Run.id).where(Run.id.in_(run_ids), Run.status == RunStatus.QUEUED.value)
            )
        )
    for queued in to_cancel:  # the trial's seeds that have not started
        queue.cancel(engine, queued)
    return True


def stop_study(engine: Engine, study_id: int) -> None:
    """Ask no more trials; cancel the queued and running runs of its unfinished trials (they end
    ``cancelled`` with what they reported, and their trials FAIL). A finished study is left."""
    with write_session(engine) as session:
        _lock(session)
        row = session.get(Study, study_id)
        if row is None:
            raise StudyNotFound(study_id)
        if row.status != StudyStatus.RUNNING.value:
            return
        row.status = StudyStatus.STOPPED.value
        run_ids = list(
            session.scalars(
                select(Run.id)
                .join(StudyTrialRun, StudyTrialRun.run_id == Run.id)
                .join(StudyTrial, StudyTrial.id == StudyTrialRun.trial_id)
                .where(
                    StudyTrial.study_id == study_id,
                    StudyTrial.state == TrialState.RUNNING.value,
                    Run.status.in_(ACTIVE_RUN_STATUSES),
                )
            )
        )
    for run_id in run_ids:
        queue.cancel(engine, run_id)
    advance_study(engine, study_id, None)  # the cancelled queued runs end their trials now


# --- reading -------------------------------------------------------------------------------


def get_study(session: Session, study_id: int) -> Study:
    row = session.get(Study, study_id)
    if row is None:
        raise StudyNotFound(study_id)
    return row


def list_studies(session: Session, *, limit: int, offset: int) -> tuple[list[Study], int]:
    total = int(session.scalar(select(func.count()).select_from(Study)) or 0)
    rows = session.scalars(select(Study).order_by(Study.id.desc()).limit(limit).offset(offset))
    return list(rows), total


@dataclass(frozen=True)
class TrialView:
    """A trial with its runs (id, status, objective value), for the API and the CLI."""

    trial: StudyTrial
    runs: list[tuple[int | None, str | None, float | None]]  # (run id, status, objective)


def trial_views(session: Session, row: Study, *, with_runs: bool = True) -> list[TrialView]:
    """The study's trials in number order, with their runs unless ``with_runs`` is False."""
    trials = session.scalars(
        select(StudyTrial).where(StudyTrial.study_id == row.id).order_by(StudyTrial.number)
    ).all()
    if not with_runs:
        return [TrialView(trial, []) for trial in trials]
    links = session.execute(
        select(
            StudyTrialRun.trial_id,
            StudyTrialRun.run_id,
            Run.id,
            Run.status,
            Run.validation_cost,
            Run.cost,
        )
        .join(StudyTrial, StudyTrial.id == StudyTrialRun.trial_id)
        .outerjoin(Run, Run.id == StudyTrialRun.run_id)
        .where(StudyTrial.study_id == row.id)
        .order_by(StudyTrialRun.trial_id, StudyTrialRun.seed_index)
    ).all()
    by_trial: dict[int, list[tuple[int | None, str | None, float | None]]] = {}
    for trial_id, link_run_id, run_id, status, validation_cost, cost in links:
        value = validation_cost if row.objective == "validation_cost" else cost
        if run_id is None:
            entry: tuple[int | None, str | None, float | None] = (link_run_id, None, None)
        else:
            entry = (run_id, status, value if value is not None and math.isfinite(value) else None)
        by_trial.setdefault(trial_id, []).append(entry)
    return [TrialView(trial, by_trial.get(trial.id, [])) for trial in trials]


def trial_counts(views: Sequence[TrialView]) -> dict[str, int]:
    counts = {state.value: 0 for state in TrialState}
    for view in views:
        counts[view.trial.state] = counts.get(view.trial.state, 0) + 1
    return counts


@dataclass(frozen=True)
class Best:
    trial: StudyTrial
    run_id: int | None  # the trial's run with the lowest objective
    config: dict[str, Any] | None  # that run's config


def best_trial(session: Session, views: Sequence[TrialView]) -> Best | None:
    """The complete trial of lowest value (the earliest among equals), or None."""
    complete = [v for v in views if v.trial.state == TrialState.COMPLETE.value]
    complete = [v for v in complete if v.trial.value is not None]
    if not complete:
        return None
    best = min(complete, key=lambda v: (v.trial.value, v.trial.number))
    scored = [(value, run_id) for run_id, _, value in best.runs if run_id and value is not None]
    run_id = min(scored)[1] if scored else None
    config = None
    if run_id is not None:
        run = session.get(Run, run_id)
        config = dict(run.config) if run is not None else None
    return Best(best.trial, run_id, config)
