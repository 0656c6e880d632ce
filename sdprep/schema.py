"""Validation of the files sdprep writes and reads against the JSON Schemas in ``schemas/``."""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

from sdprep.errors import SchemaError


@cache
def load_schema(name: str) -> dict[str, Any]:
    """The schema ``schemas/<name>.schema.json`` as a dict."""
    text = resources.files("sdprep.schemas").joinpath(f"{name}.schema.json").read_text()
    schema: dict[str, Any] = json.loads(text)
    return schema


def _inline_refs(node: Any, defs: dict[str, Any], seen: tuple[str, ...] = ()) -> Any:
    """``node`` with every local ``#/$defs/NAME`` reference replaced by its definition (acyclic schemas)."""
    if isinstance(node, dict):
        ref = node.get("$ref")
        if isinstance(ref, str) and ref.startswith("#/$defs/"):
            name = ref.rsplit("/", 1)[1]
            if name in seen:
                raise ValueError(f"recursive $ref {ref}")
            base = _inline_refs(defs[name], defs, (*seen, name))
            rest = {k: _inline_refs(v, defs, seen) for k, v in node.items() if k != "$ref"}
            return {"allOf": [base, rest]} if rest else base
        return {k: _inline_refs(v, defs, seen) for k, v in node.items() if k != "$defs"}
    if isinstance(node, list):
        return [_inline_refs(v, defs, seen) for v in node]
    return node


@cache
def _validator(name: str, inline_refs: bool) -> Any:
    import jsonschema

    schema = load_schema(name)
    if inline_refs:
        schema = _inline_refs(schema, schema.get("$defs", {}))
    return jsonschema.Draft202012Validator(schema)


def _short(value: Any, limit: int = 80) -> str:
    text = json.dumps(value, default=str) if not isinstance(value, str) else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def validate(name: str, document: Any, source: str = "document", inline_refs: bool = False) -> None:
    """Raise :class:`SchemaError` when ``document`` breaks schema ``name``.

    The message names the first bad field, what the schema expects there and what was found, e.g.
    ``manifest of s.zarr does not match store.schema.json at tile_range_m/x_min: expected type
    'number', found "a" ('a' is not of type 'number')``. ``inline_refs``: validate against the schema
    with its ``$defs`` references written out (the same checks; several times faster on documents of
    many small records, such as an info file's thousands of infos).
    """
    validator = _validator(name, inline_refs)
    errors = sorted(validator.iter_errors(document), key=lambda e: list(e.absolute_path))
    if errors:
        err = errors[0]
        where = "/".join(str(p) for p in err.absolute_path) or "(root)"
        expected = f"{err.validator} {_short(err.validator_value)}"
        raise SchemaError(
            f"{source} does not match {name}.schema.json at {where}: expected {expected}, "
            f"found {_short(err.instance)} ({err.message})"
        )
