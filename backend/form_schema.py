"""Flatten pydantic JSON schemas into the field list the browser builds its forms from.

Each field: dotted ``name``, ``type`` (integer, number, boolean, string, array), ``default``,
bounds, ``enum`` for fixed string choices, array item type and length, ``nullable`` and the
``description``. Nested models (RunConfig's ``scenario`` and ``mpc``) become dotted names.
"""

from __future__ import annotations

import re
from typing import Any

from pydantic import BaseModel

# A pattern like ^(a|b|c)$ is a fixed set of choices; a form shows it as a select.
_CHOICE_PATTERN = re.compile(r"^\^\(([A-Za-z0-9_|]+)\)\$$")


def _resolve(node: dict[str, Any], definitions: dict[str, Any]) -> dict[str, Any]:
    ref = node.get("$ref")
    if ref:
        return definitions[ref.rsplit("/", 1)[-1]]
    return node


def _field(name: str, node: dict[str, Any], default: Any, description: str) -> dict[str, Any]:
    nullable = False
    if "anyOf" in node:
        options = [option for option in node["anyOf"] if option.get("type") != "null"]
        nullable = len(options) < len(node["anyOf"])
        node = options[0] if options else {}
    items = node.get("items") or {}
    prefix_items = node.get("prefixItems")
    enum = node.get("enum")
    pattern = node.get("pattern")
    choice = _CHOICE_PATTERN.match(pattern) if pattern else None
    if enum is None and choice:
        enum = choice.group(1).split("|")
    return {
        "name": name,
        "type": node.get("type", "string"),
        "default": default,
        "minimum": node.get("minimum"),
        "maximum": node.get("maximum"),
        "exclusive_minimum": node.get("exclusiveMinimum"),
        "exclusive_maximum": node.get("exclusiveMaximum"),
        "enum": enum,
        "items_type": (prefix_items[0].get("type") if prefix_items else items.get("type")),
        "min_items": node.get("minItems", len(prefix_items) if prefix_items else None),
        "max_items": node.get("maxItems", len(prefix_items) if prefix_items else None),
        "nullable": nullable,
        "description": description,
    }


def form_fields(
    model: type[BaseModel],
    exclude: frozenset[str] = frozenset(),
    defaults: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """The model's fields, nested models flattened to dotted names, in declaration order.

    ``defaults`` (a JSON dump of a default instance) fills in defaults that the schema lacks
    (``default_factory`` fields); it defaults to ``model().model_dump(mode="json")``.
    """
    if defaults is None:
        defaults = model().model_dump(mode="json")
    schema = model.model_json_schema()
    definitions = schema.get("$defs", {})
    fields: list[dict[str, Any]] = []

    def walk(node: dict[str, Any], prefix: str, defaults: dict[str, Any]) -> None:
        for key, child in node.get("properties", {}).items():
            name = f"{prefix}{key}"
            if name in exclude:
                continue
            resolved = _resolve(child, definitions)
            if resolved.get("type") == "object" and "properties" in resolved:
                nested_defaults = defaults.get(key) or child.get("default") or {}
                walk(resolved, f"{name}.", nested_defaults)
                continue
            default = defaults[key] if key in defaults else child.get("default")
            description = child.get("description") or resolved.get("description") or ""
            fields.append(_field(name, resolved, default, description))

    walk(schema, "", defaults)
    return fields
