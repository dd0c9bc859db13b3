"""Compact storage of an episode trace: named 1-D numpy arrays in one compressed ``.npz`` blob.

``db`` does not know the trace's field names (those are ``worker.config.sink.TRACE_FIELDS``): it stores
whatever arrays it is given, by name, in the given order, and gives them back the same way.
"""

from __future__ import annotations

import io
from collections.abc import Mapping

import numpy as np

MAX_TRACE_STEPS = 10_000_000


class InvalidTrace(ValueError):
    """A trace that cannot be stored: wrong shape, unequal lengths, NaN/inf or object arrays."""


def validate_trace(arrays: Mapping[str, np.ndarray]) -> int:
    """Check ``arrays`` and return the number of steps (the common length)."""
    if not arrays:
        raise InvalidTrace("trace: no arrays")
    lengths: set[int] = set()
    for name, array in arrays.items():
        values = np.asarray(array)
        if values.ndim != 1:
            raise InvalidTrace(f"trace.{name}: expected a 1-D array, got shape {values.shape}")
        if values.dtype.kind not in "biuf":
            raise InvalidTrace(f"trace.{name}: expected numbers, got dtype {values.dtype}")
        if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
            raise InvalidTrace(f"trace.{name}: contains NaN or inf")
        lengths.add(int(values.shape[0]))
    if len(lengths) != 1:
        raise InvalidTrace(f"trace: arrays have different lengths {sorted(lengths)}")
    steps = lengths.pop()
    if steps > MAX_TRACE_STEPS:
        raise InvalidTrace(f"trace: {steps} steps is more than {MAX_TRACE_STEPS}")
    return steps


def encode_trace(arrays: Mapping[str, np.ndarray]) -> bytes:
    """The arrays as compressed ``.npz`` bytes (after ``validate_trace``)."""
    validate_trace(arrays)
    buffer = io.BytesIO()
    named = {name: np.asarray(array) for name, array in arrays.items()}
    np.savez_compressed(buffer, **named)  # type: ignore[arg-type]
    return buffer.getvalue()


def decode_trace(data: bytes, fields: list[str] | None = None) -> dict[str, np.ndarray]:
    """Arrays by name from ``encode_trace`` bytes, in ``fields`` order when given."""
    with np.load(io.BytesIO(data), allow_pickle=False) as archive:
        names = fields if fields is not None else list(archive.files)
        return {name: archive[name] for name in names}
