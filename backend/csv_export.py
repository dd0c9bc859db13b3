"""CSV files that spreadsheets cannot be tricked with and pandas reads with numeric dtypes.

Text cells beginning with ``= + - @``, tab or carriage return are prefixed with ``'`` (OWASP
"CSV injection"); numbers are written as numbers, so a negative return stays ``-0.12`` and not
``'-0.12``. Missing and non-finite numbers become empty cells (pandas reads them as NaN).
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterable, Iterator, Sequence
from datetime import UTC, datetime
from typing import Any

from fastapi.responses import StreamingResponse

FORMULA_PREFIXES: tuple[str, ...] = ("=", "+", "-", "@", "\t", "\r")
ROWS_PER_CHUNK = 500  # rows written per streamed chunk: few syscalls, bounded memory
_UNSAFE_FILENAME_CHARS = re.compile(r"[^A-Za-z0-9._-]+")
MAX_FILENAME_CHARS = 100


def neutralise_text(text: str) -> str:
    """Prefix a quote to text that a spreadsheet would evaluate as a formula."""
    if text.startswith(FORMULA_PREFIXES):
        return "'" + text
    return text


def csv_cell(value: Any) -> str | int | float:
    """One cell: numbers stay numbers, everything else becomes neutralised text."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else ""
    if isinstance(value, datetime):  # stored naive UTC; written like the JSON responses
        aware = value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
        return aware.isoformat().replace("+00:00", "Z")
    if isinstance(value, list | tuple):
        return neutralise_text(";".join(str(item) for item in value))
    return neutralise_text(str(value))


def csv_lines(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Iterator[str]:
    """The file as text chunks: the header, then rows in groups of ``ROWS_PER_CHUNK``."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\r\n")
    writer.writerow([neutralise_text(name) for name in header])
    pending = 0
    for row in rows:
        writer.writerow([csv_cell(value) for value in row])
        pending += 1
        if pending >= ROWS_PER_CHUNK:
            yield buffer.getvalue()
            buffer.seek(0)
            buffer.truncate()
            pending = 0
    yield buffer.getvalue()


def safe_filename(name: str, suffix: str = ".csv") -> str:
    """A download name made of ``[A-Za-z0-9._-]`` only (never empty, never hidden)."""
    stem = _UNSAFE_FILENAME_CHARS.sub("_", name).strip("._") or "export"
    return stem[:MAX_FILENAME_CHARS] + suffix


def csv_response(
    filename: str, header: Sequence[str], rows: Iterable[Sequence[Any]]
) -> StreamingResponse:
    """A streamed attachment; ``rows`` must already be materialised (no open DB session)."""
    return StreamingResponse(
        csv_lines(header, rows),
        media_type="text/csv; charset=utf-8",
        headers={"Content-Disposition": f'attachment; filename="{safe_filename(filename)}"'},
    )
