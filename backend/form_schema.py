"""Flatten pydantic JSON schemas into the field list the browser builds its forms from.

Each field: dotted ``name``, ``type`` (integer, number, boolean, string, array), ``default``,
bounds, ``enum`` for fixed string choices, array item type and length, ``nullable``, the
``description`` and ``variants``. Nested models (RunConfig's ``scenario`` and ``mpc``) become
dotted names.

A discriminated union (``oneOf`` with a ``discriminator``, e.g. ``scenario.path``, chosen by
``kind``) becomes a select of the discriminator, ``<name>.<discriminator>`` (``enum``: the
variants' tags in declaration order; ``variants`` null), followed by every variant's fields as
``<name>.<field>``, each with ``variants``: the tags it applies to. A field that several variants
declare alike (same type, bounds and default; ``start_m`` of two paths) is listed once with all
their tags; declared differently, it is listed once per variant, under the same name. Every
other field has ``variants`` null. An array of arrays (``scenario.path.points``, [[x, y], ...])
has ``items_type`` "array".
"""

from __future__ import annotations

import re
from typing import Any

from pydantic import BaseModel

# A pattern like ^(a|b|c)$ is a fixed set of choices; a form shows it as a select.
_CHOICE_PATTERN = re.compile(r"^\^\(([A-Za-z0-9_|]+)\)\$$")
# What makes two variants' fields of one name the same field (all but description, variants).
_SHARED_KEYS = (
    "type",
    "default",
    "minimum",
    "maximum",
    "exclusive_minimum",
    "exclusive_maximum",
    "enum",
    "items_type",
    "min_items",
    "max_items",
    "nullable",
)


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
        "variants": None,
    }


def _is_union(node: dict[str, Any]) -> bool:
    return "oneOf" in node and isinstance(node.get("discriminator"), dict)


def _union_fields(
    name: str,
    node: dict[str, Any],
    definitions: dict[str, Any],
    default: Any,
    description: str,
) -> list[dict[str, Any]]:
    """The discriminator's select, then each variant's fields tagged with their variants."""
    discriminator = node["discriminator"]["propertyName"]
    default = default if isinstance(default, dict) else {}
    variants = [_resolve(option, definitions) for option in node["oneOf"]]
    tags: list[str] = []
    fields: list[dict[str, Any]] = []
    for variant in variants:
        properties = variant.get("properties", {})
        tag_node = properties.get(discriminator, {})
        tag = tag_node.get("const", tag_node.get("default"))
        if tag is None:
            tag = (tag_node.get("enum") or [None])[0]
        if tag is None:
            continue
        tag = str(tag)
        tags.append(tag)
        is_default_variant = default.get(discriminator) == tag
        for key, child in properties.items():
            if key == discriminator:
                continue
            resolved = _resolve(child, definitions)
            value = default[key] if is_default_variant and key in default else child.get("default")
            text = child.get("description") or resolved.get("description") or ""
            field = _field(f"{name}.{key}", resolved, value, text)
            same = next(
                (
                    other
                    for other in fields
                    if other["name"] == field["name"]
                    and all(other[k] == field[k] for k in _SHARED_KEYS)
                ),
                None,
            )
            if same is None:
                field["variants"] = [tag]
                field["_descriptions"] = {tag: text}
                fields.append(field)
            else:
                same["variants"].append(tag)
                same["_descriptions"][tag] = text
    for field in fields:
        texts: dict[str, str] = field.pop("_descriptions")
        distinct = {text for text in texts.values() if text}
        if len(distinct) > 1:
            # One field, different words per variant: say which words are whose.
            parts = [f"{tag}: {text.rstrip('.')}" for tag, text in texts.items() if text]
            field["description"] = "; ".join(parts) + "."
    kind_default = default.get(discriminator, node.get("default", {}).get(discriminator))
    selector = _field(
        f"{name}.{discriminator}",
        {"type": "string", "enum": tags},
        kind_default if kind_default is not None else (tags[0] if tags else None),
        description,
    )
    return [selector, *fields]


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
            if _is_union(resolved):
                fields.extend(_union_fields(name, resolved, definitions, default, description))
                continue
            fields.append(_field(name, resolved, default, description))

    walk(schema, "", defaults)
    return fields
