"""``GET /api/compare``: runs side by side, a Table-I-style matrix (method x rho_c) and the
config keys in which the runs differ (``config_diff``, also ``GET /api/compare/config.csv``)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

from backend.responses import (
    OUTCOME_KEYS,
    SUMMARY_KEYS,
    flatten,
    json_object,
    method_of,
    summary_of,
)
from backend.schemas import (
    CompareCell,
    CompareMatrix,
    CompareOut,
    CompareRun,
    ConfigDiff,
    ConfigDiffRow,
    ConfigEqualKey,
    OutcomeSums,
    Summary,
    finite_float,
)
from db.models import Run, RunStatus
from worker.config.algorithms import ALGORITHM_NAMES


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    """Mean and sample std (n - 1, as the report's) over a cell's runs; no std for one run."""
    if not values:
        return None, None
    mean = math.fsum(values) / len(values)
    if len(values) == 1:
        return mean, None
    variance = math.fsum((v - mean) ** 2 for v in values) / (len(values) - 1)
    return mean, math.sqrt(variance)


def _cell(members: list[CompareRun]) -> CompareCell:
    means: dict[str, float | None] = {}
    stds: dict[str, float | None] = {}
    for key in SUMMARY_KEYS:
        values = [
            v
            for v in (getattr(m.summary, "return_" if key == "return" else key) for m in members)
            if v is not None
        ]
        means[key], stds[key] = _mean_std(values)
    sums: dict[str, float | None] = {}
    for key in OUTCOME_KEYS:
        counts = [v for v in (getattr(m.summary, key) for m in members) if v is not None]
        sums[key] = math.fsum(counts) if counts else None
    first = members[0]
    return CompareCell(
        algorithm=first.algorithm,
        method=first.method,
        baseline_setting=first.baseline_setting,
        method_family=first.method_family,
        observation=first.observation,
        evaluation_protocol=first.evaluation_protocol,
        rho_c=first.rho_c,
        n=len(members),
        run_ids=[m.id for m in members],
        mean=Summary.model_validate(means),
        std=Summary.model_validate(stds),
        sum=OutcomeSums.model_validate(sums),
    )


_ABSENT = object()


def _canonical(value: Any) -> str:
    """A JSON value as comparable text: 1 and 1.0, or true and 1, are different values here."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def config_diff(runs: Sequence[Run]) -> ConfigDiff:
    """The runs' stored configs, flattened to dotted keys (in the order the keys first appear),
    split into the keys whose value differs among the runs (absent counts as a value of its
    own) and those equal in all of them."""
    flats = [flatten(json_object(run.config) or {}) for run in runs]
    keys = list(dict.fromkeys(key for flat in flats for key in flat))
    differing: list[ConfigDiffRow] = []
    equal: list[ConfigEqualKey] = []
    for key in keys:
        values = [flat.get(key, _ABSENT) for flat in flats]
        texts = {"" if value is _ABSENT else _canonical(value) for value in values}
        if len(texts) == 1:
            equal.append(ConfigEqualKey(key=key, value=values[0]))
            continue
        differing.append(
            ConfigDiffRow(
                key=key,
                values=[None if value is _ABSENT else value for value in values],
                absent=[
                    run.id for run, value in zip(runs, values, strict=True) if value is _ABSENT
                ],
            )
        )
    return ConfigDiff(run_ids=[run.id for run in runs], differing=differing, equal=equal)


def compare_runs(runs: Sequence[Run]) -> CompareOut:
    """``runs`` (in the order asked for) and one matrix cell per method and rho_c."""
    rows = [
        CompareRun(
            id=run.id,
            name=run.name or "",
            algorithm=run.algorithm,
            **method_of(run),
            rho_c=finite_float(run.rho_c) or 0.0,
            seed=run.seed,
            status=run.status,
            summary=summary_of(run),
        )
        for run in runs
    ]
    # One cell per method (not algorithm): periodic k2 and k5, or ddqn with and without the
    # steps-since-event observation, are different arms and are never averaged together.
    groups: dict[tuple[str, str, float], list[CompareRun]] = {}
    for row in rows:
        if row.status == RunStatus.SUCCEEDED.value and row.summary.cost is not None:
            groups.setdefault((row.algorithm, row.method, row.rho_c), []).append(row)
    cells = [_cell(members) for members in groups.values()]
    order = {name: index for index, name in enumerate(ALGORITHM_NAMES)}
    cells.sort(key=lambda c: (order.get(c.algorithm, len(order)), c.algorithm, c.method, c.rho_c))
    algorithms = sorted({c.algorithm for c in cells}, key=lambda a: (order.get(a, len(order)), a))
    return CompareOut(
        runs=rows,
        matrix=CompareMatrix(
            algorithms=algorithms,
            methods=list(dict.fromkeys(c.method for c in cells)),  # in the cells' order
            rho_c=sorted({c.rho_c for c in cells}),
            cells=cells,
        ),
        config_diff=config_diff(runs),
    )
