"""What a run reports, checked before it is stored: ``MetricBatch`` and its validation.

Every value is validated and converted before the queue's transaction starts (``db.queue``), so
a NaN, an infinity or a malformed record raises ``NonFiniteMetric`` naming where it was, and
nothing of the write is stored. The rows built here are keyed by (run id, attempt): the fence
of the write that stores them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from db.errors import QueueError
from db.models import EVALUATION_LABEL_MAX_CHARS, OUTCOMES
from db.traces import encode_trace, validate_trace


class NonFiniteMetric(QueueError, ValueError):
    """A metric was NaN or infinite (or a trace malformed); nothing of the write was stored."""


@dataclass
class MetricBatch:
    """Records reported by a run since the last write, stored in one transaction.

    ``episodes``: dicts with the fields of ``worker.config.sink.EpisodeRecord`` (episode, env_step,
    train_return, A_f, E_mpc, length). ``evaluations``: the fields of ``EvaluationRecord`` without
    the trace (episode, env_step, eval_return, cost, A_f, E_mpc, mpc_solves, mpc_time_s, and
    validation_cost, None when the run has no validation starts).
    ``traces``: (episode, {name: 1-D array}). ``progress``: the latest fraction, if any.
    """

    episodes: list[Mapping[str, Any]] = field(default_factory=list)
    evaluations: list[Mapping[str, Any]] = field(default_factory=list)
    traces: list[tuple[int, Mapping[str, np.ndarray]]] = field(default_factory=list)
    progress: float | None = None
    log_lines: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.episodes) + len(self.evaluations) + len(self.traces) + len(self.log_lines)

    def is_empty(self) -> bool:
        return len(self) == 0 and self.progress is None


def require_finite(where: str, value: Any) -> None:
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise NonFiniteMetric(f"{where}: expected a number, got {type(value).__name__}")
    if not math.isfinite(float(value)):
        raise NonFiniteMetric(f"{where}: {float(value)} is not a finite number")


_EPISODE_FIELDS = {  # record field -> (column attribute, integer?)
    "env_step": ("env_step", True),
    "train_return": ("train_return", False),
    "A_f": ("A_f", False),
    "E_mpc": ("E_mpc", False),
    "length": ("length", True),
}
_EVALUATION_FIELDS = {
    "eval_return": ("eval_return", False),
    "cost": ("eval_cost", False),
    "A_f": ("eval_A_f", False),
    "E_mpc": ("eval_E_mpc", False),
    "mpc_solves": ("eval_mpc_solves", True),
    "mpc_time_s": ("eval_mpc_time_s", False),
    "validation_cost": ("eval_validation_cost", False),
}
# EvaluatedEpisodeRecord field -> (column attribute, integer?)
_EVALUATED_EPISODE_FIELDS = {
    "return": ("return_", False),  # the record's return_ (or return)
    "cost": ("cost", False),
    "A_f": ("A_f", False),
    "E_mpc": ("E_mpc", False),
    "mpc_solves": ("mpc_solves", True),
    "mpc_time_s": ("mpc_time_s", False),
    "length": ("length", True),
}
MAX_JSON_DEPTH = 32


def _row(
    kind: str, record: Mapping[str, Any], fields: Mapping[str, tuple[str, bool]]
) -> dict[str, Any]:
    episode = record.get("episode")
    if not isinstance(episode, int | np.integer) or isinstance(episode, bool) or episode < 0:
        raise NonFiniteMetric(f"{kind}.episode: expected an integer >= 0, got {episode!r}")
    row: dict[str, Any] = {"episode": int(episode)}
    for name, (column, integer) in fields.items():
        value = record.get(name)
        require_finite(f"{kind} {episode}: {name}", value)
        if value is not None:
            row[column] = int(value) if integer else float(value)
    return row


def evaluated_episode_row(
    run_id: int, attempt: int, position: int, record: Mapping[str, Any]
) -> dict[str, Any]:
    """A row of ``evaluation_episodes`` from one ``EvaluatedEpisodeRecord`` dict (validated)."""
    labels = {}
    for name in ("model", "set"):
        label = record.get(name)
        if not isinstance(label, str) or not 0 < len(label) <= EVALUATION_LABEL_MAX_CHARS:
            raise NonFiniteMetric(
                f"evaluated episode {position}: {name}: expected a name of 1.."
                f"{EVALUATION_LABEL_MAX_CHARS} characters, got {label!r}"
            )
        labels[name] = label
    index = record.get("index")
    if not isinstance(index, int | np.integer) or isinstance(index, bool) or index < 0:
        raise NonFiniteMetric(
            f"evaluated episode {position}: index: expected an integer >= 0, got {index!r}"
        )
    where = f"evaluated episode {labels['model']}/{labels['set']}/{int(index)}"
    outcome = record.get("outcome")
    if outcome not in OUTCOMES:
        raise NonFiniteMetric(f"{where}: outcome: expected one of {OUTCOMES}, got {outcome!r}")
    values = {
        **record,
        "return": record["return_"] if "return_" in record else record.get("return"),
    }
    row: dict[str, Any] = {
        "run_id": run_id,
        "attempt": attempt,
        "model": labels["model"],
        "set_name": labels["set"],
        "start_index": int(index),
        "outcome": outcome,
    }
    for name, (column, integer) in _EVALUATED_EPISODE_FIELDS.items():
        value = values.get(name)
        if value is None:
            raise NonFiniteMetric(f"{where}: {name}: missing")
        require_finite(f"{where}: {name}", value)
        row[column] = int(value) if integer else float(value)
    return row


def finite_json(where: str, value: Any, depth: int = 0) -> Any:
    """``value`` as plain JSON (numpy scalars made Python numbers); ``NonFiniteMetric`` naming
    the dotted path of the first NaN/inf or of anything JSON cannot hold."""
    if depth > MAX_JSON_DEPTH:
        raise NonFiniteMetric(f"{where}: nested deeper than {MAX_JSON_DEPTH} levels")
    if value is None or isinstance(value, str | bool):
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        if not math.isfinite(float(value)):
            raise NonFiniteMetric(f"{where}: {float(value)} is not a finite number")
        return float(value)
    if isinstance(value, Mapping):
        result = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise NonFiniteMetric(f"{where}: key {key!r} is not a string")
            result[key] = finite_json(f"{where}.{key}", item, depth + 1)
        return result
    if isinstance(value, list | tuple):
        return [finite_json(f"{where}.{i}", item, depth + 1) for i, item in enumerate(value)]
    raise NonFiniteMetric(f"{where}: {type(value).__name__} is not JSON")


def prepare_batch(
    run_id: int, attempt: int, batch: MetricBatch
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """Validate and convert everything before the transaction (so a bad value writes nothing)."""
    episodes = [_row("episode", r, _EPISODE_FIELDS) for r in batch.episodes]
    for row in episodes:
        row.setdefault("env_step", 0)
        row.update(run_id=run_id, attempt=attempt)
    evaluations = [_row("evaluation", r, _EVALUATION_FIELDS) for r in batch.evaluations]
    for row, record in zip(evaluations, batch.evaluations, strict=True):
        row["env_step"] = int(record.get("env_step") or 0)
    traces = []
    for episode, arrays in batch.traces:
        try:
            steps = validate_trace(arrays)
        except ValueError as error:
            raise NonFiniteMetric(f"trace of episode {episode}: {error}") from None
        traces.append(
            {
                "run_id": run_id,
                "attempt": attempt,
                "episode": int(episode),
                "steps": steps,
                "fields": list(arrays),
                "data": encode_trace(arrays),
            }
        )
    if batch.progress is not None:
        require_finite("progress", batch.progress)
    return episodes, evaluations, traces
