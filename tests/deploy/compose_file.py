"""Reading docker-compose.yml as Docker Compose would, for the deploy tests."""

from __future__ import annotations

import re

_VARIABLE = re.compile(r"\$\{(\w+)(?::-([^}]*))?\}")


def interpolate(value: str, environment: dict[str, str]) -> str:
    """Compose's ``${NAME:-default}`` and ``${NAME}`` substitution, from ``environment``."""
    return _VARIABLE.sub(lambda m: environment.get(m.group(1)) or (m.group(2) or ""), value)
