"""Pure functions of the backend: CSV neutralisation, downsampling, form fields, tokens, errors."""

from __future__ import annotations

import csv
import io
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import TypeAdapter, ValidationError

from backend.csv_export import csv_cell, csv_lines, neutralise_text, safe_filename
from backend.downsampling import downsample_columns, min_max_indices
from backend.errors import field_name, validation_error_items
from backend.form_schema import form_fields
from backend.run_models import RunSubmission
from backend.security import token_matches
from backend.sse import format_event
from backend.submission import queue_refusal
from backend.trace_cache import TraceCache
from worker.config import RunConfig
from worker.config.algorithms import ALGORITHMS, THRESHOLD_VARIANTS


@pytest.mark.parametrize("text", ["=1+1", "+1", "-1", "@SUM(A1)", "\tx", "\rx", '=HYPERLINK("x")'])
def test_formula_like_text_gets_a_leading_quote(text: str) -> None:
    assert neutralise_text(text) == "'" + text


@pytest.mark.parametrize("text", ["plain", "a=b", "1-2", "", " =x"])
def test_ordinary_text_is_unchanged(text: str) -> None:
    assert neutralise_text(text) == text


def test_numbers_stay_numbers_and_missing_values_are_empty() -> None:
    assert csv_cell(-0.25) == -0.25
    assert csv_cell(-3) == -3
    assert csv_cell(True) == 1
    assert csv_cell(None) == ""
    assert csv_cell(float("nan")) == ""
    assert csv_cell(float("-inf")) == ""
    assert csv_cell("-3") == "'-3"  # text that looks like a number is still text
    assert csv_cell(["a", "=b"]) == "a;=b"


def test_csv_lines_round_trip_through_the_csv_module() -> None:
    rows = [[1, "=cmd", -0.5, None], [2, 'say "hi", ok', 1e-9, "x\ny"]]
    text = "".join(csv_lines(["id", "name", "value", "note"], rows))
    parsed = list(csv.reader(io.StringIO(text)))
    assert parsed[0] == ["id", "name", "value", "note"]
    assert parsed[1] == ["1", "'=cmd", "-0.5", ""]
    assert parsed[2] == ["2", 'say "hi", ok', "1e-09", "x\ny"]


def test_csv_lines_streams_in_chunks() -> None:
    chunks = list(csv_lines(["n"], ([i] for i in range(1200))))
    assert len(chunks) == 3
    assert "".join(chunks).count("\r\n") == 1201


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("runs", "runs.csv"),
        ("../../etc/passwd", "etc_passwd.csv"),
        ('a"b;c\r\n', "a_b_c.csv"),
        ("", "export.csv"),
    ],
)
def test_safe_filename(name: str, expected: str) -> None:
    assert safe_filename(name) == expected


def test_too_small_a_budget_for_the_series_is_refused() -> None:
    with pytest.raises(ValueError, match="max_points must be >= 6"):
        min_max_indices([np.arange(50.0), np.arange(50.0)], 50, 5)


def test_short_series_are_returned_whole() -> None:
    assert min_max_indices([np.arange(5.0)], 5, 10).tolist() == [0, 1, 2, 3, 4]


def test_a_single_spike_survives_downsampling() -> None:
    values = np.zeros(100_000)
    values[54_321] = 7.0
    values[77_777] = -3.0
    columns = {"t": np.arange(100_000) * 0.01, "y": values}
    sampled, original = downsample_columns(columns, 200, ["y"])
    assert original == 100_000
    assert len(sampled["y"]) <= 200
    assert 7.0 in sampled["y"] and -3.0 in sampled["y"]
    assert sampled["t"][0] == 0.0 and sampled["t"][-1] == pytest.approx(999.99)


@settings(max_examples=60, deadline=None)
@given(
    length=st.integers(2, 3000),
    max_points=st.integers(8, 500),
    series_count=st.integers(1, 3),
    seed=st.integers(0, 2**16),
)
def test_downsampling_keeps_first_last_and_every_bucket_extreme(
    length: int, max_points: int, series_count: int, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    series = [rng.standard_normal(length) for _ in range(series_count)]
    indices = min_max_indices(series, length, max_points)
    assert len(indices) == length if length <= max_points else len(indices) <= max_points
    assert indices[0] == 0 and indices[-1] == length - 1
    assert np.all(np.diff(indices) > 0)  # sorted, unique: real steps in order
    if length > max_points:
        # The global extremes are always kept (they are their bucket's extremes).
        for values in series:
            assert values.argmax() in indices and values.argmin() in indices


def test_form_fields_give_types_defaults_and_bounds() -> None:
    fields = {f["name"]: f for f in form_fields(ALGORITHMS["ddqn"].hyperparameters)}
    assert fields["batch_size"]["type"] == "integer"
    assert fields["batch_size"]["default"] == 64
    assert fields["batch_size"]["minimum"] == 1 and fields["batch_size"]["maximum"] == 4096
    assert fields["learning_rate"]["exclusive_minimum"] == 0.0
    assert fields["hidden_sizes"]["default"] == [128, 128, 128]
    assert fields["hidden_sizes"]["items_type"] == "integer"
    threshold = {f["name"]: f for f in form_fields(ALGORITHMS["threshold"].hyperparameters)}
    assert threshold["variant"]["enum"] == list(THRESHOLD_VARIANTS)


def test_run_config_fields_are_dotted_and_nullable_is_marked() -> None:
    defaults = RunConfig(algorithm="always").model_dump(mode="json")
    fields = {f["name"]: f for f in form_fields(RunConfig, frozenset({"algorithm"}), defaults)}
    assert "algorithm" not in fields
    assert fields["scenario.dt_s"]["default"] == 0.2
    assert fields["scenario.initial_state"]["min_items"] == 6
    assert fields["mpc.torque_rate_bound_nm"]["nullable"] is True
    assert fields["mpc.horizon"]["maximum"] == 50


def test_token_comparison() -> None:
    assert token_matches("abc", "abc")
    assert not token_matches("abd", "abc")
    assert not token_matches("ä", "abc")  # non-ASCII does not raise


def test_field_name_drops_the_source() -> None:
    assert field_name(["body", "scenario", "dt_s"]) == "scenario.dt_s"
    assert field_name(["query", "limit"]) == "limit"
    assert field_name(["body"]) == "body"


def test_sse_event_format_has_no_nan() -> None:
    text = format_event("run", {"x": float("nan"), "y": [1.5]}, event_id=3)
    assert text == 'event: run\nid: 3\ndata: {"x":null,"y":[1.5]}\n\n'


def test_trace_cache_evicts_least_recently_used_by_bytes() -> None:
    cache = TraceCache(max_bytes=3 * 800)  # room for three 100-float traces
    loads: list[str] = []

    def loader(name: str) -> Callable[[], dict[str, np.ndarray]]:
        def load() -> dict[str, np.ndarray]:
            loads.append(name)
            return {"y": np.zeros(100)}

        return load

    for name in ["a", "b", "c", "a", "d", "a", "b"]:
        arrays = cache.get_or_load(name, loader(name))
    assert loads == ["a", "b", "c", "d", "b"]  # "b" was the least recently used when "d" came
    assert cache.size_bytes <= 3 * 800
    with pytest.raises(ValueError):
        arrays["y"][0] = 1.0  # cached arrays are shared, hence read-only
    huge = cache.get_or_load("huge", lambda: {"y": np.zeros(10_000)})
    assert len(huge["y"]) == 10_000 and cache.size_bytes <= 3 * 800  # too big to keep


def test_validation_errors_carry_pydantic_locations_and_messages() -> None:
    body = {
        "algorithm": "ddqn",
        "hyperparameters": {"batch_size": 0},
        "evaluation": {"action_selection": "sample"},
        "observation": {"kind": "features", "steps_since_event": True},
    }
    with pytest.raises(ValidationError) as raised:
        TypeAdapter(RunSubmission).validate_python(body)
    errors = validation_error_items(raised.value, ("body",))
    assert [(e["field"], e["loc"]) for e in errors] == [
        ("observation.steps_since_event", ["body", "observation", "steps_since_event"]),
        ("evaluation.action_selection", ["body", "evaluation", "action_selection"]),
        ("hyperparameters.batch_size", ["body", "hyperparameters", "batch_size"]),
    ]
    # a validator's own message, never pydantic's "Value error, " prefix
    assert errors[0]["msg"].startswith("the features observation always holds")


def test_queue_refusals_are_422_on_the_body() -> None:
    error = queue_refusal(ValueError("tags: at most 32 tags"))
    assert error.errors == [
        {"field": "body", "loc": ["body"], "msg": "tags: at most 32 tags", "type": "value_error"}
    ]
