"""Min/max-bucket downsampling of per-step traces for plotting.

Every returned point is a real step (nothing is interpolated). The steps between the first and the
last are cut into equal buckets; each bucket keeps, for every series, the step of its minimum and
of its maximum, so a one-step spike in any series survives at any zoom level. The first and last
steps are always kept.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np


def min_points_for(series_count: int) -> int:
    """The smallest budget that keeps one bucket's min and max of every series."""
    return 2 + max(2 * series_count, 1)


def min_max_indices(series: Sequence[np.ndarray], length: int, max_points: int) -> np.ndarray:
    """Sorted unique step indices (at most ``max_points``) that keep every series' shape.

    ``series`` are the arrays whose extremes must survive (all of length ``length``).
    """
    if length <= max_points:
        return np.arange(length)
    needed = min_points_for(len(series))
    if max_points < needed:
        raise ValueError(f"max_points must be >= {needed} for {len(series)} series")
    interior = length - 2  # steps 1 .. length-2; 0 and length-1 are kept anyway
    points_per_bucket = 2 * len(series) if series else 1
    buckets = (max_points - 2) // points_per_bucket
    bucket_size = math.ceil(interior / buckets)
    full_rows = interior // bucket_size  # complete buckets; a shorter last one may follow
    starts = np.arange(math.ceil(interior / bucket_size)) * bucket_size + 1
    if not series:
        return np.unique(np.concatenate([[0, length - 1], starts]))
    kept = [np.array([0, length - 1])]
    for values in series:
        inner = np.asarray(values[1 : length - 1])
        if inner.dtype.kind == "f" and np.isnan(inner).any():
            inner = np.nan_to_num(
                inner, nan=float(np.nanmean(inner)) if np.isfinite(inner).any() else 0.0
            )
        # A contiguous slice reshaped into buckets is a view: no copy of long traces.
        grid = inner[: full_rows * bucket_size].reshape(full_rows, bucket_size)
        kept.append(starts[:full_rows] + grid.argmin(axis=1))
        kept.append(starts[:full_rows] + grid.argmax(axis=1))
        if full_rows * bucket_size < interior:
            tail = inner[full_rows * bucket_size :]
            kept.append(starts[-1:] + tail.argmin())
            kept.append(starts[-1:] + tail.argmax())
    return np.unique(np.concatenate(kept))


def downsample_columns(
    columns: Mapping[str, np.ndarray], max_points: int, keep_extremes_of: Sequence[str]
) -> tuple[dict[str, np.ndarray], int]:
    """Downsample parallel columns; returns the selected columns and the original length."""
    lengths = {len(values) for values in columns.values()}
    if len(lengths) > 1:
        raise ValueError(f"columns differ in length: {sorted(lengths)}")
    length = lengths.pop() if lengths else 0
    indices = min_max_indices([columns[name] for name in keep_extremes_of], length, max_points)
    return {name: np.asarray(values)[indices] for name, values in columns.items()}, length
