"""Scalar types of requests and responses: ids, names, tags, UTC times, enumerations.

Each states in its JSON schema exactly what it accepts (the OpenAPI document is the contract).
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import TYPE_CHECKING, Annotated, Any, Literal, TypeAlias

from pydantic import AfterValidator, Field, PlainSerializer

from db.queries import RUN_STATUSES, SORT_KEYS
from worker.config.algorithms import ALGORITHM_NAMES, ALGORITHMS

MAX_ID = 2**31 - 1  # ids are 32-bit integers on PostgreSQL
NAME_MAX_CHARS = 200
TAG_MAX_CHARS = 50
MAX_TAGS = 20
CONTROL_CHARS = r"\x00-\x1f\x7f"  # regex escapes: every engine reads them
# What str.strip() removes besides the control characters (which names and tags never hold).
UNICODE_SPACES = " \x85\xa0\u1680\u2000-\u200a\u2028\u2029\u202f\u205f\u3000"
# Tags are matched as whole JSON strings and joined with ";" in CSV files, hence the exclusions;
# surrounding white space is trimmed, so a tag needs one other character.
_TAG_CHAR = f'[^{CONTROL_CHARS}",;\\\\]'
_TAG_SOLID_CHAR = f'[^{CONTROL_CHARS}{UNICODE_SPACES}",;\\\\]'
TAG_PATTERN = f"^{_TAG_CHAR}*{_TAG_SOLID_CHAR}{_TAG_CHAR}*$"
NAME_PATTERN = f"^[^{CONTROL_CHARS}]*$"
TEXT_PATTERN = r"^[^\x00]*$"  # PostgreSQL text cannot hold NUL


def literal(values: tuple[str, ...]) -> Any:
    """``Literal[values...]``: an enumeration in the schema."""
    return Literal.__getitem__(values)


LEARNED_ALGORITHMS: tuple[str, ...] = tuple(n for n, s in ALGORITHMS.items() if s.learned)
if TYPE_CHECKING:  # enumerations built from the registries: plain strings to the type checker
    AlgorithmName: TypeAlias = str
    LearnedAlgorithmName: TypeAlias = str
    RunStatusName: TypeAlias = str
    SortKey: TypeAlias = str
else:
    AlgorithmName = Annotated[
        literal(ALGORITHM_NAMES),
        Field(description="Trigger policy: " + ", ".join(ALGORITHM_NAMES)),
    ]
    LearnedAlgorithmName = Annotated[
        literal(LEARNED_ALGORITHMS), Field(description="A learned policy.")
    ]
    RunStatusName = literal(RUN_STATUSES)
    SortKey = Annotated[
        literal(SORT_KEYS),
        Field(description="A run column or summary key; '-' prefix: descending."),
    ]


def _encodable(text: str) -> str:
    """Reject lone surrogates: they cannot be stored as UTF-8."""
    text.encode("utf-8")
    return text


def _iso_utc(value: datetime) -> str:
    if value.tzinfo is None:
        value = value.replace(tzinfo=UTC)
    return value.astimezone(UTC).isoformat().replace("+00:00", "Z")


def _unique(values: list[Any]) -> list[Any]:
    if len(set(values)) != len(values):
        raise ValueError("duplicate values")
    return values


def unique_list(item: Any, *, min_length: int = 0, max_length: int | None = None) -> Any:
    """``list[item]`` without repeats (``uniqueItems`` in the schema)."""
    return Annotated[
        list[item],
        Field(
            min_length=min_length, max_length=max_length, json_schema_extra={"uniqueItems": True}
        ),
        AfterValidator(_unique),
    ]


UtcDatetime = Annotated[datetime, PlainSerializer(_iso_utc, return_type=str)]
RunName = Annotated[
    str, Field(max_length=NAME_MAX_CHARS, pattern=NAME_PATTERN), AfterValidator(_encodable)
]
Tag = Annotated[
    str,
    Field(max_length=TAG_MAX_CHARS, pattern=TAG_PATTERN, description="Trimmed: ' x ' is 'x'."),
    AfterValidator(_encodable),
    AfterValidator(str.strip),
]
TagList = Annotated[list[Tag], Field(max_length=MAX_TAGS)]
TagFilter = Annotated[str, Field(max_length=TAG_MAX_CHARS, pattern=TAG_PATTERN)]
